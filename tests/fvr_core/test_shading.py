"""Directional shading (fvr_core.shading) against the closed-form projection of L . grad g of Gaussian blobs
(fvr_core.reference.gaussian_blobs_projection with ``gradient_along``)."""

from __future__ import annotations

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, view_from_angles
from fvr_core.reference import gaussian_blobs, gaussian_blobs_projection, relative_error
from fvr_core.shading import directional_derivative, light_direction, shade

BLOBS = [(1.0, (11.0, 10.5, 9.0), 2.0), (0.5, (13.0, 9.0, 11.0), 1.6)]


@pytest.mark.parametrize(
    "spacing, rotation, angle, size",
    [
        ((1.0, 1.0, 1.0), view_from_angles(0.0, 0.0), 0.0, 64),
        ((0.7, 1.3, 1.0), view_from_angles(30.0, 20.0), 135.0, 63),
        ((1.1, 0.9, 2.0), view_from_angles(-70.0, 45.0), -60.0, 64),
    ],
)
def test_shading_is_the_projection_of_the_gradient_along_the_light(spacing, rotation, angle, size) -> None:
    volume = Volume(gaussian_blobs((24, 22, 20), BLOBS).astype(np.float32), spacing=spacing)
    renderer = FourierRenderer(volume, n_spectra=4, image_size=size, cache=None)
    tf = TransferFunction.threshold(-1e30)
    renderer.refine(tf)
    frame = renderer.render(rotation, tf)
    g = frame.geometry
    dc, dr = light_direction(angle)
    world_l = dc * g.right + dr * g.down
    exact = gaussian_blobs_projection(volume, BLOBS, g, gradient_along=world_l)
    got = directional_derivative(frame.image, g.pixel_size, angle)
    assert relative_error(got, exact) < 1e-3
    # the shaded image is the image plus the relief times that derivative
    relief = 2.0 * g.pixel_size
    expected = gaussian_blobs_projection(volume, BLOBS, g) + relief * exact
    assert relative_error(shade(frame.image, g.pixel_size, angle, relief, clip_negative=False), expected) < 1e-3
    assert relative_error(shade(frame.image, g.pixel_size, angle, relief), np.maximum(expected, 0.0)) < 1e-3


def test_no_relief_is_the_image_and_bad_arguments_are_named() -> None:
    image = np.random.default_rng(0).random((16, 12)).astype(np.float32)
    np.testing.assert_array_equal(shade(image, 0.5, 30.0, 0.0), image)
    with pytest.raises(ValueError, match="pixel size"):
        directional_derivative(image, 0.0, 0.0)
    with pytest.raises(ValueError, match="light angle"):
        shade(image, 1.0, float("nan"), 1.0)
    with pytest.raises(ValueError, match="2-D"):
        directional_derivative(image[0], 1.0, 0.0)


def test_the_readout_of_a_shaded_frame_is_within_its_factors_of_the_measured_error() -> None:
    """The accuracy readout covers shading: a dragged shaded frame's estimate (the truncation times the shading
    gain of the frame's own spectrum, and the slice residual) within 2x of the error measured against the shaded
    projection and never under it by more than 1.5x, on the head phantom where the truncation dominates (dense
    bone) and where the slice residual does (bone, soft tissue), with the light from two sides."""
    from fvr_core.effects import Effects
    from fvr_core.phantom import head_phantom
    from tests.fvr_core.test_effects import OVER, UNDER, measured_and_estimated

    # finer than the effects tests' phantom: at 3 mm voxels the dragged frames' exact edges are 0.2-0.6 % off the
    # projection, more than the plain readout says (its truncation), and shading's derivative shows it
    r = FourierRenderer(head_phantom((96, 96, 84), (2.0, 2.0, 2.5)), image_size=128, cache=None)
    oblique, front = view_from_angles(37.0, -23.0), view_from_angles(0.0, 0.0)
    cases = [  # without the gain the first is under by 1.6x (the plain readout: 2.4 % where the shaded is 3.9 %)
        (TransferFunction.threshold(700.0, soft=20.0), front, 315.0),
        (TransferFunction.threshold(700.0, soft=20.0), oblique, 315.0),
        (TransferFunction.threshold(1000.0), oblique, 200.0),
        (TransferFunction.threshold(300.0), oblique, 315.0),
        (TransferFunction.window(-100.0, 150.0, 40.0), oblique, 60.0),
    ]
    gains = []
    for tf, rotation, light in cases:
        m, e, readout = measured_and_estimated(r, Effects(relief_px=3.0, light_deg=light), tf, rotation, False, 128)
        assert m / UNDER <= e <= OVER * m, (tf.describe(), m, e)
        gains.append(readout["per_transfer"][0]["shading_gain"])
    assert all(1.2 < g < 3.0 for g in gains), gains  # shading raises the relative error: the derivative is rougher
