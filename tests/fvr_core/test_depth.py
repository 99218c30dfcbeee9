"""Depth cueing (fvr_core.depth) against the closed-form projection of (a + b z) g of Gaussian blobs
(fvr_core.reference.gaussian_blobs_projection with ``depth_weight``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, view_from_angles
from fvr_core.depth import check_strength, depth_cued_frame, depth_range, ramp
from fvr_core.reference import (
    depth_weighted_projections,
    exact_projection,
    gaussian_blobs,
    gaussian_blobs_projection,
    relative_error,
)
from fvr_core.renderer import ImageGeometry, View

#: blobs at different depths (so the ramp changes the image) of sigma >= 1.6 voxels (band-limited)
BLOBS = [(1.0, (11.0, 10.5, 9.0), 2.0), (0.5, (15.0, 7.0, 13.0), 1.6), (0.8, (6.0, 14.0, 6.0), 1.8)]
ALL = TransferFunction.threshold(-1e30)  # keeps every value: the classified volume is the blobs themselves


def _renderer(spacing, size, storage="int16") -> tuple[Volume, FourierRenderer]:
    volume = Volume(gaussian_blobs((22, 21, 20), BLOBS).astype(np.float32), spacing=spacing)
    return volume, FourierRenderer(volume, n_spectra=4, image_size=size, storage=storage, cache=None)


@pytest.mark.parametrize(
    "spacing, rotation, size",
    [
        ((1.0, 1.0, 1.0), view_from_angles(0.0, 0.0), 48),
        ((0.7, 1.3, 1.0), view_from_angles(30.0, 20.0), 47),
        ((1.1, 0.9, 2.0), view_from_angles(-70.0, 45.0), 48),
        ((1.0, 1.0, 1.0), view_from_angles(143.0, -61.0), 50),
    ],
)
@pytest.mark.parametrize("method", ["gather", "difference"])
def test_depth_cue_is_the_projection_of_the_ramp_weighted_volume(spacing, rotation, size, method) -> None:
    volume, r = _renderer(spacing, size)
    r.refine(ALL)
    for strength in (0.0, 0.6, 1.0):
        frame = depth_cued_frame(r, rotation, ALL, strength, method=method)
        a, b = frame.timings["depth_ramp"]
        exact = gaussian_blobs_projection(volume, BLOBS, frame.geometry, depth_weight=(a, b))
        assert relative_error(frame.image, exact) < 1e-3  # 0.8-2.4e-4 measured
    # the z term alone (a = 0) is the hard part: it is the derivative of the spectrum (measured: the
    # difference 5-9e-4, the kernel's derivative 0.7-3.9e-3)
    frame = depth_cued_frame(r, rotation, ALL, 0.0, weights=(0.0, 0.1), method=method)
    exact = gaussian_blobs_projection(volume, BLOBS, frame.geometry, depth_weight=(0.0, 0.1))
    assert relative_error(frame.image, exact) < (1e-3 if method == "difference" else 5e-3)


def test_the_two_routes_agree_on_the_basis_spectra() -> None:
    """Unrefined (int16 basis spectra, M = 4, a soft threshold): the fused gather and the difference agree."""
    volume, r = _renderer((0.9, 1.0, 1.2), 44)
    tf = TransferFunction.threshold(0.1, soft=0.05)
    rot = view_from_angles(-20.0, 65.0)
    g = depth_cued_frame(r, rot, tf, 0.9, method="gather").image
    d = depth_cued_frame(r, rot, tf, 0.9, method="difference").image
    assert relative_error(g, d) < 1e-3
    with pytest.raises(ValueError, match="method"):
        depth_cued_frame(r, rot, tf, 0.9, method="exact")


def test_no_depth_cue_is_the_plain_frame_and_the_ramp_spans_the_box() -> None:
    volume, r = _renderer((1.0, 1.0, 1.0), 32)
    rot = view_from_angles(20.0, 10.0)
    r.refine(ALL)
    plain = r.render(rot, ALL)
    cued = depth_cued_frame(r, rot, ALL, 0.0)
    assert relative_error(cued.image, plain.image) < 1e-4
    z0, z1 = depth_range(r, plain.geometry)
    a, b = ramp(0.8, z0, z1)
    assert a + b * z0 == pytest.approx(1.0) and a + b * z1 == pytest.approx(0.2)


def test_the_ramp_spans_what_the_transfer_function_keeps() -> None:
    """A CT's box above the floor holds the air of its field of view: the ramp spans the depth of the voxels the
    transfer function keeps (to a block), so a kept object far from the box's faces gets the whole strength."""
    from fvr_core.depth import DEPTH_BLOCK

    data = np.full((64, 40, 48), -1000.0, np.float32)  # air (above a CT's floor) everywhere
    data[20:30, 10:30, 8:40] = 40.0  # soft tissue
    data[22:26, 12:20, 30:36] = 900.0  # a bone at the back, along z
    vol = Volume(data, spacing=(1.0, 1.0, 2.0), units="HU")
    r = FourierRenderer(vol, n_spectra=4, image_size=32, cache=None)
    geo = r.geometry(np.eye(3))  # the view along +z: z = 2 mm per k
    k_of = lambda z: z / 2.0 + (vol.shape[2] - 1) / 2.0  # noqa: E731  (the image centre is the volume's)
    whole = depth_range(r, geo)  # the box above the floor: the whole volume
    assert k_of(whole[0]) == pytest.approx(0.0) and k_of(whole[1]) == pytest.approx(vol.shape[2] - 1)
    near, far = (k_of(z) for z in depth_range(r, geo, [TransferFunction.threshold(500.0)]))
    assert 30 - DEPTH_BLOCK < near <= 30 and 35 <= far < 35 + DEPTH_BLOCK  # the bone's k = 30..35
    near, far = (k_of(z) for z in depth_range(r, geo, [TransferFunction.window(0.0, 100.0, soft=20.0)]))
    assert 8 - DEPTH_BLOCK < near <= 8 and 39 <= far < 39 + DEPTH_BLOCK  # the soft tissue's 8..39
    both = depth_range(r, geo, [TransferFunction.threshold(500.0), TransferFunction.window(0.0, 100.0)])
    assert both == depth_range(r, geo, [TransferFunction.window(0.0, 100.0)])  # the union
    assert depth_range(r, geo, [TransferFunction.threshold(5000.0)]) == whole  # keeps nothing: the box
    bone = TransferFunction.threshold(500.0)
    r.refine(bone)
    frame = depth_cued_frame(r, np.eye(3), bone, 1.0)
    a, b = frame.timings["depth_ramp"]
    z_near, z_far = depth_range(r, frame.geometry, [bone])
    assert a + b * z_near == pytest.approx(1.0) and a + b * z_far == pytest.approx(0.0)  # all of the strength


def test_front_and_back_differ_only_with_depth_cueing() -> None:
    """A plain X-ray from the back is the mirror image of the front one; depth cueing tells them apart."""
    volume, r = _renderer((1.0, 1.0, 1.0), 40)
    r.refine(ALL)
    front = view_from_angles(0.0, 0.0)
    back = front @ np.diag([-1.0, 1.0, -1.0])  # turned about the image's down axis: right and view flip
    plain_f, plain_b = r.render(front, ALL).image, r.render(back, ALL).image
    assert relative_error(plain_b[:, ::-1], plain_f) < 2e-2  # mirror images (even size: exact up to the grid)
    cued_f = depth_cued_frame(r, front, ALL, 1.0).image
    cued_b = depth_cued_frame(r, back, ALL, 1.0).image
    assert relative_error(cued_b[:, ::-1], cued_f) > 0.2


def test_a_dragged_depth_cued_frame_carries_only_the_basis_error() -> None:
    """Unrefined: the M basis spectra with the frame's coefficients, within the transfer function's truncation
    (the basis alone's: the exact edges' splat has no depth weight)."""
    volume, r = _renderer((1.0, 1.0, 1.0), 40)
    tf = TransferFunction.threshold(0.2, soft=0.1)
    rot = view_from_angles(37.0, -23.0)
    frame = depth_cued_frame(r, rot, tf, 0.7)
    basis = View(r, frame.geometry).render(tf, exact_edges=False)
    r.refine(tf)
    settled = depth_cued_frame(r, rot, tf, 0.7)
    exact_plain = r.render(rot, tf)
    assert relative_error(frame.image, settled.image) < 1.5 * relative_error(basis.image, exact_plain.image) + 1e-3


def test_bad_strengths_are_named() -> None:
    assert check_strength(0.5) == 0.5
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="depth-cue strength"):
            check_strength(bad)
    with pytest.raises(TypeError, match="depth-cue strength"):
        check_strength("strong")


def test_the_readout_of_a_depth_cued_frame_is_within_its_factors_and_settled_names_its_residual() -> None:
    """The accuracy readout covers the depth cue: dragged, the depth-weighted truncation of the basis (no exact
    edges) within 2x of the error measured against the projection of the ramp-weighted voxels averaged over each
    pixel's footprint and never under it by more than 1.5x, on the head phantom at three thresholds; settled, the
    depth-cued slice's residual (DEPTH_RESIDUAL, not 0) with the pixels' ringing and resolution, within the same
    factors."""
    from fvr_core.depth import DEPTH_RESIDUAL
    from fvr_core.effects import Effects
    from tests.fvr_core.test_classes import _rotation
    from tests.fvr_core.test_effects import OVER, READOUT_TRANSFERS, UNDER, head_phantom_small, measured_and_estimated

    r = FourierRenderer(head_phantom_small(), image_size=96, cache=None)
    for tf in READOUT_TRANSFERS:
        m, e, readout = measured_and_estimated(r, Effects(depth=0.7), tf, _rotation(5), settle=False)
        assert m / UNDER <= e <= OVER * m, (tf.describe(), m, e)
        assert not readout["per_transfer"][0]["refined"] and readout["per_transfer"][0]["truncation"] > 0.0
    m, e, readout = measured_and_estimated(r, Effects(depth=0.7), READOUT_TRANSFERS[0], view_from_angles(0, 0), True)
    entry = readout["per_transfer"][0]
    assert entry["refined"] and e == pytest.approx(math.hypot(DEPTH_RESIDUAL, entry["resolution"]))
    assert m / UNDER <= e <= OVER * m, (m, e)


def test_depth_weighted_projection_of_a_column_and_of_two_voxels_is_the_hand_computed_one() -> None:
    """reference.depth_weighted_projections by hand: along an index axis (spacing 2 mm) a column of four unit voxels
    at depths -3, -1, 1, 3 mm weighs to 2 sum w(z); obliquely (the cube's diagonal) two voxels at depths -2 sqrt 3
    and 5 / sqrt 3 split by a step weight at z = 0 give each voxel's own unweighted projection, and the two add up
    to the plain one."""
    data = np.zeros((3, 3, 4))
    data[1, 1, :] = 1.0
    vol = Volume(data, spacing=(1.0, 1.0, 2.0))
    geo = ImageGeometry(np.eye(3), vol.world_from_index(np.array([1.0, 1.0, 1.5])), 1.0, (3, 3))
    mu = 0.5
    img = depth_weighted_projections(vol, geo, data, [lambda z: np.exp(-mu * (z + 3.0)), lambda z: 0.4 - 0.1 * z])
    want = 2.0 * sum(np.exp(-mu * k) for k in (0.0, 2.0, 4.0, 6.0))
    assert img[0, 1, 1] == pytest.approx(want, rel=1e-12) and img[1, 1, 1] == pytest.approx(2.0 * 4 * 0.4)
    assert np.count_nonzero(img[0]) == 1  # the other pixels miss the column

    near, far = np.zeros((9, 9, 9)), np.zeros((9, 9, 9))
    near[2, 2, 2] = far[6, 5, 6] = 1.0  # depths -2 sqrt 3 and 5 / sqrt 3, on different pixels
    d = np.ones(3) / np.sqrt(3.0)
    right = np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0)
    rot = np.column_stack([right, np.cross(d, right), d])
    vol = Volume(near + far)
    geo = ImageGeometry(rot, vol.world_from_index(np.array([4.0, 4.0, 4.0])), 0.5, (21, 21))
    both = vol.data
    front, back = depth_weighted_projections(vol, geo, both, [lambda z: (z < 0) * 1.0, lambda z: (z >= 0) * 1.0])
    assert front.max() > 0 and back.max() > 0 and np.abs(front - back).max() > 0.5 * front.max()
    np.testing.assert_allclose(front, exact_projection(vol, geo, near), rtol=0, atol=1e-12)
    np.testing.assert_allclose(back, exact_projection(vol, geo, far), rtol=0, atol=1e-12)
    np.testing.assert_allclose(front + back, exact_projection(vol, geo, both), rtol=0, atol=1e-12)
