"""Crop boxes (index <-> mm), cropped volumes and their sidecar record, and the patient-table rule."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, named_view
from fvr_core.crop import CropBox, box_from_mm, box_to_mm, crop_record, crop_volume, find_table
from fvr_core.reference import aligned_geometry, classified, exact_projection, relative_error

DIRECTIONS = {
    "identity": np.eye(3),
    "flipped": np.diag([-1.0, -1.0, 1.0]),  # NIfTI RAS stored as LPS (example_ct)
    "permuted": np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
}


def _volume(direction: np.ndarray, shape=(21, 18, 15)) -> Volume:
    rng = np.random.default_rng(1)
    return Volume(
        rng.integers(-1000, 1000, shape).astype(np.int16),
        spacing=(0.8, 1.1, 2.0),
        origin=(5.0, -7.0, 30.0),
        direction=direction,
        units="HU",
    )


@pytest.mark.parametrize("name", DIRECTIONS)
def test_a_box_in_mm_is_the_index_box_it_was_made_from(name) -> None:
    vol = _volume(DIRECTIONS[name])
    box = CropBox((3, 2, 4), (17, 11, 13))
    mm = box_to_mm(vol, box)
    assert box_from_mm(vol, mm) == box
    # half a voxel more or less in mm keeps the same voxels (centres decide)
    shrink = mm + np.array([[0.3, -0.3]] * 3) * np.min(vol.spacing)
    grow = mm + np.array([[-0.3, 0.3]] * 3) * np.min(vol.spacing)
    assert box_from_mm(vol, shrink) != box  # the corner voxels' centres are now outside
    assert box_from_mm(vol, grow) == box


@pytest.mark.parametrize("name", DIRECTIONS)
def test_a_cropped_volume_keeps_its_voxels_where_they_were(name) -> None:
    vol = _volume(DIRECTIONS[name])
    box = CropBox((3, 2, 4), (17, 11, 13))
    sub = crop_volume(vol, box)
    assert sub.shape == box.shape
    np.testing.assert_array_equal(sub.data, vol.data[3:17, 2:11, 4:13])
    ijk = np.array([[0, 0, 0], [5, 3, 2], [13, 8, 8]])
    np.testing.assert_allclose(sub.world_from_index(ijk), vol.world_from_index(ijk + np.array(box.start)), atol=1e-9)
    np.testing.assert_allclose(box_to_mm(sub, CropBox.full(sub.shape)), box_to_mm(vol, box), atol=1e-9)


def test_the_crop_record_names_the_files_voxels_after_a_loader_crop_and_downsample(tmp_path) -> None:
    import nrrd

    from fvr_core.io import load_volume

    data = np.arange(30 * 26 * 22, dtype=np.int16).reshape(30, 26, 22)
    path = tmp_path / "v.nrrd"
    nrrd.write(str(path), data, {"space": "left-posterior-superior", "space directions": np.diag([1.0, 1.0, 2.0])})
    whole = load_volume(path)
    assert crop_record(whole) is None
    vol = load_volume(path, crop=((4, 24), (0, 26), (2, 20)), downsample=2)  # file voxels 4, 6, ..., 22 along i
    sub = crop_volume(vol, CropBox((1, 2, 3), (6, 10, 8)))
    rec = crop_record(sub)
    assert rec["file_shape"] == [30, 26, 22] and rec["step"] == [2, 2, 2]
    assert rec["index_ranges"] == [[6, 15], [4, 19], [8, 17]]
    first, last = (np.array(r) for r in zip(*rec["index_ranges"]))
    np.testing.assert_array_equal(sub.data, data[6:15:2, 4:19:2, 8:17:2])
    np.testing.assert_allclose(np.array(rec["bounds_mm_lps"]).T, whole.world_from_index(np.stack([first, last - 1])))


def test_bad_boxes_are_refused_with_the_range_to_choose_from() -> None:
    vol = _volume(np.eye(3))
    with pytest.raises(ValueError, match="does not fit the volume"):
        crop_volume(vol, CropBox((0, 0, 0), (22, 18, 15)))
    with pytest.raises(ValueError, match="fewer than 2 voxels.*choose a box that overlaps"):
        box_from_mm(vol, [[500, 600], [-7, 0], [30, 40]])
    with pytest.raises(ValueError, match="three finite"):
        box_from_mm(vol, [[1, 0], [0, 1], [0, 1]])


def test_the_image_of_a_cropped_volume_is_the_exact_projection_of_the_crop() -> None:
    """Two blobs, one of them cropped away: the refined image of the crop equals the exact projection of the
    cropped volume, and differs from the uncropped one by the blob that was removed."""
    data = np.full((40, 36, 30), -1000, np.int16)
    data[8:18, 10:26, 8:22] = 700
    data[24:34, 12:24, 10:20] = 400
    vol = Volume(data, spacing=(1.0, 1.5, 1.0), units="HU")
    box = box_from_mm(vol, [[0.0, 20.0], [0.0, 60.0], [0.0, 40.0]])
    assert box == CropBox((0, 0, 0), (21, 36, 30))
    sub = crop_volume(vol, box)
    tf = TransferFunction.threshold(300.0)
    rot = named_view("anterior")
    r = FourierRenderer(sub, n_spectra=4)
    r.refine(tf)
    geo = aligned_geometry(sub, rot)
    frame = r.render(rot, tf, pixel_size=geo.pixel_size, image_size=geo.shape[0], centre=geo.centre)
    ref = exact_projection(sub, frame.geometry, classified(sub, tf, r.floor))
    whole = exact_projection(vol, frame.geometry, classified(vol, tf, r.floor))
    err = relative_error(frame.image, ref)
    assert err < 0.02
    assert relative_error(frame.image, whole) > max(0.2, 10 * err)  # the 400 HU blob is gone


def _phantom_with_table(gap: int) -> Volume:
    """A water ellipsoid body lying on a slab table (posterior: +j) with a ``gap`` voxels thick mattress
    (-850 HU, below the rule's threshold) between them, joined by a thin strip of denser foam (-300 HU)."""
    shape = (64, 56, 40)
    i, j, k = np.indices(shape)
    data = np.full(shape, -1000, np.int16)
    body = ((i - 32) / 26.0) ** 2 + ((j - 24) / 16.0) ** 2 < 1.0
    data[body] = 40
    data[(i - 32) ** 2 + (j - 20) ** 2 < 16] = 900  # a spine-like bone
    back = int(np.max(j[body]))
    data[4:60, back + 1 + gap : back + 5 + gap, :] = 200  # the table slab, the whole length
    data[4:60, back + 1 : back + 1 + gap, :] = -850
    data[30:34, back + 1 : back + 1 + gap, :] = -300
    return Volume(data, spacing=(1.0, 1.0, 2.5), units="HU", modality="CT")


@pytest.mark.parametrize("gap", [1, 3])
def test_the_table_behind_a_phantom_body_is_cropped_away_and_the_body_kept(gap) -> None:
    vol = _phantom_with_table(gap)
    found = find_table(vol)
    assert found is not None
    sub = crop_volume(vol, found.box)
    kept = np.zeros(vol.shape, bool)
    kept[found.box.slices] = True
    assert not np.any(kept & (vol.data == 200)), "the table must be outside the crop"
    assert np.all(kept[(vol.data == 40) | (vol.data == 900)]), "the body must stay inside"
    table, strip = np.sum(vol.data == 200), np.sum(vol.data == -300)
    assert table <= found.removed_voxels <= table + strip  # the table, and the strip or part of it
    assert sub.shape[1] < vol.shape[1] and sub.shape[0] == vol.shape[0]


def test_a_phantom_without_a_table_gets_no_crop() -> None:
    vol = _phantom_with_table(1)
    data = np.where(np.isin(vol.data, (200, -300, -850)), -1000, vol.data).astype(np.int16)
    assert find_table(vol.replace(data=data)) is None


def test_the_table_rule_on_the_real_cts() -> None:
    """example_ct (abdomen, supine on a curved table): the table behind the back is cut, nothing of the body;
    the Visible Human head: the head rest below the neck; ct_cropped (already cropped to the chest): none."""
    from fvr_core.io import load_volume
    from fvr_testdata import data_file

    abdomen = load_volume(data_file("totalsegmentator/example_ct.nii.gz"))
    found = find_table(abdomen)
    assert found is not None and found.removed_voxels > 1000
    # the table is cut behind the body's back: the crop keeps most of the posterior extent
    full = box_to_mm(abdomen, CropBox.full(abdomen.shape))[1]
    assert full[1] - 30 < found.cut_y_mm < full[1]
    assert find_table(load_volume(data_file("totalsegmentator/ct_cropped.nii.gz"))) is None
    head = load_volume(data_file("visible_human_female_head_512x512x234_HU.nrrd"), downsample=2)
    found = find_table(head)
    assert found is not None
    assert 330 < found.cut_y_mm < 390  # behind the skull's back (y 356 mm), before the rest (y 388 mm and on)


def test_fvr_render_crop_mm_writes_the_crop_in_the_sidecar(tmp_path) -> None:
    import nrrd

    from fvr_core.cli import main

    data = np.full((30, 26, 22), -1000, np.int16)
    data[8:22, 6:20, 5:17] = 40
    data[12:18, 10:16, 8:14] = 1500
    path = tmp_path / "vol.nrrd"
    nrrd.write(str(path), data, {"space": "left-posterior-superior", "space directions": np.diag([1.0, 1.0, 2.0])})
    common = ["--size", "32", "--terms", "2", "--tau", "300"]
    mm = ["--crop-mm", "3", "20.2", "0", "25", "4", "30"]
    assert main([str(path), "-o", str(tmp_path / "mm.npy"), *mm, *common]) == 0
    assert main([str(path), "-o", str(tmp_path / "ix.npy"), "--crop", "3", "21", "0", "26", "2", "16", *common]) == 0
    rec = json.loads((tmp_path / "mm.npy.json").read_text())["volume"]["crop"]
    assert rec["index_ranges"] == [[3, 21], [0, 26], [2, 16]]
    assert rec["bounds_mm_lps"] == [[3.0, 20.0], [0.0, 25.0], [4.0, 30.0]]
    np.testing.assert_allclose(np.load(tmp_path / "mm.npy"), np.load(tmp_path / "ix.npy"), atol=1e-4)
    assert json.loads((tmp_path / "ix.npy.json").read_text())["volume"]["crop"] == rec
    assert main([str(path), "-o", str(tmp_path / "x.npy"), "--crop-mm", "100", "200", "0", "5", "0", "5"]) == 2
