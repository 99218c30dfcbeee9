"""Resolution that follows the data: the fitted geometry (the view's projected extent at the data's pixel size)
holds the whole projection, without wrap-around, and ``fvr render`` uses it by default."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, named_view, view_from_angles
from fvr_core.cli import main
from fvr_core.reference import bandlimited_projection, classified, relative_error
from fvr_core.renderer import ImageGeometry, View


@pytest.fixture(scope="module")
def flat_volume() -> Volume:
    """A flat, anisotropic, off-centre slab of blobs: its projected extent differs a lot between views."""
    rng = np.random.default_rng(3)
    data = np.zeros((40, 28, 12), np.int16)
    data[4:36, 3:25, 2:10] = 200
    data[10:14, 8:12, 4:8] = 1200  # a sharp bright insert: ringing tails reach the field's border
    data += rng.integers(0, 30, data.shape, dtype=np.int16)
    return Volume(data, spacing=(0.9, 1.1, 1.6), origin=(-30.0, 12.0, 5.0))


@pytest.fixture(scope="module")
def refined(flat_volume):
    r = FourierRenderer(flat_volume, n_spectra=3, cache=None)
    tf = TransferFunction.threshold(100.0)
    r.refine(tf)
    return r, tf


@pytest.mark.parametrize(
    "rotation",
    [named_view("anterior"), named_view("left"), view_from_angles(35.0, 25.0)],
    ids=["front", "side", "oblique"],
)
def test_fitted_geometry_is_the_projected_extent_and_does_not_wrap(flat_volume, refined, rotation) -> None:
    r, tf = refined
    geo = r.fitted_geometry(rotation)
    # pixels of the finest in-plane spacing (all axes for the oblique view)
    cos = np.abs(flat_volume.direction.T @ rotation[:, 2])
    in_plane = np.asarray(flat_volume.spacing)[cos < 1 - 1e-6]
    assert geo.pixel_size == pytest.approx(float(in_plane.min()))
    # the field holds the projected box of voxel centres plus the margin, and no more
    n = np.asarray(flat_volume.shape) - 1
    corners = flat_volume.world_from_index(np.array([[(0, n[a])[b >> a & 1] for a in range(3)] for b in range(8)]))
    u, v = (corners - geo.centre) @ geo.right, (corners - geo.centre) @ geo.down
    assert np.abs(u).max() <= geo.pixel_size * (geo.shape[1] / 2 - 8)
    assert np.abs(v).max() <= geo.pixel_size * (geo.shape[0] / 2 - 8)
    step = max(flat_volume.spacing) + 6 * geo.pixel_size  # one voxel and the even, FFT-friendly rounding
    assert (geo.shape[1] - 16) * geo.pixel_size <= u.max() - u.min() + step  # tight: not the diagonal
    assert (geo.shape[0] - 16) * geo.pixel_size <= v.max() - v.min() + step
    assert r.working_geometry(geo) is geo  # rendered as is: no larger working image needed
    frame = View(r, geo).render(tf)
    cls = classified(flat_volume, tf, r.floor)
    # the oracle on a much wider periodic field, cropped: what the image is when nothing wraps around
    wide = (geo.shape[0] + 64, geo.shape[1] + 64)
    far = bandlimited_projection(flat_volume, geo, cls, period=wide)
    own = bandlimited_projection(flat_volume, geo, cls)
    assert relative_error(frame.image, own) < 1e-3  # exact on its own field
    assert relative_error(frame.image, far) < 1e-2  # and the margin keeps the wrapped tails under 1 %


def test_working_geometry_widens_only_the_axis_that_needs_it(refined) -> None:
    r, _ = refined
    geo = r.fitted_geometry(named_view("anterior"))
    low = ImageGeometry(geo.rotation, geo.centre, geo.pixel_size, (16, geo.shape[1]))  # too few rows only
    work = r.working_geometry(low)
    assert work.shape[1] == geo.shape[1] and work.shape[0] > 16 and work.shape[0] % 2 == 0


def test_fitted_geometry_refuses_bad_arguments(refined) -> None:
    r, _ = refined
    with pytest.raises(ValueError, match="margin"):
        r.fitted_geometry(named_view("anterior"), margin=-1)
    with pytest.raises(ValueError, match="pixel_size"):
        r.fitted_geometry(named_view("anterior"), pixel_size=0.0)
    with pytest.raises(ValueError, match="more than 8192"):
        r.fitted_geometry(named_view("anterior"), pixel_size=1e-3)


def test_fvr_render_defaults_to_the_datas_resolution(flat_volume, tmp_path, capsys) -> None:
    path = tmp_path / "slab.npy"
    np.save(path, np.asarray(flat_volume.data))
    common = [str(path), "--spacing", "0.9", "1.1", "1.6", "--tau", "100", "--terms", "2", "--view", "left"]
    assert main([*common, "-o", str(tmp_path / "auto.npy")]) == 0
    side = json.loads((tmp_path / "auto.npy.json").read_text())
    # the left view looks along i: its in-plane axes j (1.1 mm) and k (1.6 mm)
    assert side["geometry"]["pixel_size_mm"] == pytest.approx(1.1)
    img = np.load(tmp_path / "auto.npy")
    assert img.shape == tuple(side["geometry"]["shape_rows_cols"])
    assert img.shape[1] * 1.1 >= 28 * 1.1 and img.shape[0] * 1.1 >= 12 * 1.6  # holds the projected extent
    assert main([*common, "--size", "64", "-o", str(tmp_path / "sq.npy")]) == 0
    sq = json.loads((tmp_path / "sq.npy.json").read_text())
    assert sq["geometry"]["shape_rows_cols"] == [64, 64]
    diag = float(np.linalg.norm(np.asarray(flat_volume.shape) * np.array([0.9, 1.1, 1.6])))
    assert sq["geometry"]["pixel_size_mm"] == pytest.approx(diag / 64)
    assert main([*common, "--pixel-size", "2.5", "-o", str(tmp_path / "px.npy")]) == 0
    assert json.loads((tmp_path / "px.npy.json").read_text())["geometry"]["pixel_size_mm"] == pytest.approx(2.5)
    capsys.readouterr()
    assert main([*common, "--pixel-size", "2.5", "--size", "64", "-o", str(tmp_path / "both.npy")]) == 2
    err = capsys.readouterr().err
    assert "not both" in err and len(err.strip().splitlines()) == 1
