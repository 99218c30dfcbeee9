"""Directional shading (fvr_core.shading) against the closed-form projection of L . grad g of Gaussian blobs."""

from __future__ import annotations

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, view_from_angles
from fvr_core.reference import gaussian_blobs, gaussian_blobs_projection, relative_error
from fvr_core.shading import directional_derivative, light_direction, shade


def blobs_gradient_projection(volume, blobs, geometry, direction) -> np.ndarray:
    """The exact line integrals of direction . grad g for the blobs of fvr_core.reference.gaussian_blobs, with
    ``direction`` perpendicular to the view: d/dL of each blob's closed-form projection,
    P(p) = a sqrt(2 pi / q) exp(-f(r) / 2), f = r.S.r - (d.S.r)^2 / q, so dP/dL = -P (L.S.r - (d.S.r)(L.S.d) / q)."""
    a = volume.index_to_world
    d = geometry.view_direction
    p = geometry.pixel_centres().reshape(-1, 3)
    out = np.zeros(p.shape[0])
    for amplitude, centre, sigma in blobs:
        mean = volume.world_from_index(np.asarray(centre, dtype=float))
        s_inv = np.linalg.inv(sigma**2 * a @ a.T)
        r = p - mean
        q = float(d @ s_inv @ d)
        sr = r @ s_inv
        proj = amplitude * np.sqrt(2.0 * np.pi / q) * np.exp(-0.5 * (np.einsum("ij,ij->i", sr, r) - (sr @ d) ** 2 / q))
        out += -proj * (sr @ direction - (sr @ d) * float(direction @ s_inv @ d) / q)
    return out.reshape(geometry.shape)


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
    exact = blobs_gradient_projection(volume, BLOBS, g, world_l)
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
