"""fvr_core.display: the display window, the encodings, and publishing outputs without a race (issue 15, item 2)."""

from __future__ import annotations

import errno
import json
import os
import stat
import subprocess
import sys
import threading

import numpy as np
import pytest

from fvr_core.display import (
    OutputExistsError,
    auto_window,
    check_targets,
    publish,
    publish_image,
    to_uint8,
    to_uint16,
    window_unit,
    write_image,
)


def test_auto_window_is_zero_to_the_998th_percentile_and_ignores_ringing() -> None:
    image = np.linspace(0.0, 1000.0, 100 * 100, dtype=np.float32).reshape(100, 100)
    lo, hi = auto_window(image)
    assert lo == 0.0 and hi == pytest.approx(np.percentile(image, 99.8), rel=2e-3)
    image[0, 0] = -500.0  # negative values are ringing: they never take the contrast
    assert auto_window(image)[0] == 0.0
    # a sparse threshold: one small bright object in ringing of 5 % of its peak (issue 14, tau 2921 HU)
    rng = np.random.default_rng(1)
    sparse = (0.05 * rng.standard_normal((256, 256))).astype(np.float32)
    sparse[128:131, 128:131] = 1.0
    lo, hi = auto_window(sparse)
    assert lo == 0.0 and hi >= 0.25  # the ringing stays below a fifth of the grey range
    assert auto_window(np.zeros((4, 4))) == (0.0, 1.0)  # never an empty window
    assert auto_window(np.full((4, 4), -3.0)) == (0.0, 1.0)  # nothing at or above 0: still a window
    # how many pixels ring below 0 does not move the window: the percentile ranks the pixels at or above 0
    ramp = np.linspace(0.0, 1000.0, 100 * 100, dtype=np.float32).reshape(100, 100)
    ringing = np.concatenate([ramp, np.full((300, 100), -1.0, np.float32)])  # three times as many below 0
    assert auto_window(ringing) == auto_window(ramp)
    flat = np.full((4, 4), 7.0)
    lo, hi = auto_window(flat)
    assert hi > lo


def test_uint8_and_uint16_encodings_round_trip() -> None:
    image = np.array([[-1.0, 0.0], [5.0, 10.0]])
    assert to_uint8(image, (0.0, 10.0)).tolist() == [[0, 0], [128, 255]]
    assert to_uint8(image, (0.0, 10.0), invert=True).tolist() == [[255, 255], [128, 0]]  # 127.5 rounds to even
    u16, offset, scale = to_uint16(image)
    assert offset == -1.0
    np.testing.assert_allclose(offset + u16 * scale, image, atol=scale)


def test_tiff_has_one_description_and_the_pixel_size(tmp_path) -> None:
    import tifffile

    image = np.random.default_rng(0).random((8, 8)) * 100 - 3
    enc = write_image(tmp_path / "a.tif", image, pixel_size_mm=0.5)
    with tifffile.TiffFile(tmp_path / "a.tif") as tif:
        page = tif.pages[0]
        descriptions = [t for t in page.tags.values() if t.name == "ImageDescription"]
        assert len(descriptions) == 1
        assert json.loads(descriptions[0].value) == {"value_offset": enc["offset"], "value_scale": enc["scale"]}
        assert page.tags["XResolution"].value[0] / page.tags["XResolution"].value[1] == pytest.approx(20.0)
        np.testing.assert_allclose(enc["offset"] + page.asarray() * enc["scale"], image, atol=enc["scale"])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_image_is_never_written(tmp_path, bad) -> None:
    image = np.ones((4, 4), np.float32)
    image[1, 2] = bad
    for ext in (".npy", ".png", ".tif"):
        with pytest.raises(ValueError, match="1 non-finite pixel"):
            publish_image(tmp_path / f"a{ext}", image, lambda enc: {})
    assert list(tmp_path.iterdir()) == []


def test_publish_writes_image_and_sidecar_with_ordinary_permissions(tmp_path) -> None:
    image = np.arange(16, dtype=np.float32).reshape(4, 4)
    paths = publish_image(tmp_path / "a.npy", image, lambda enc: {"file_encoding": enc})
    assert [p.name for p in paths] == ["a.npy", "a.npy.json"]
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), image)
    assert json.loads((tmp_path / "a.npy.json").read_text())["file_encoding"]["encoding"].startswith("float32")
    umask = os.umask(0)
    os.umask(umask)
    for p in paths:  # not mkstemp's 0600: an ordinary new file
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npy", "a.npy.json"]  # no temporary files left


def test_publish_never_replaces_without_overwrite(tmp_path) -> None:
    (tmp_path / "a.png.json").write_text("theirs")
    image = np.ones((4, 4), np.float32)
    with pytest.raises(OutputExistsError, match="a.png.json appeared"):
        publish_image(tmp_path / "a.png", image, lambda enc: {})
    # the image it had claimed is removed again: all or nothing, and the other file is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png.json"]
    assert (tmp_path / "a.png.json").read_text() == "theirs"
    publish_image(tmp_path / "a.png", image, lambda enc: {"mine": True}, overwrite=True)
    assert json.loads((tmp_path / "a.png.json").read_text()) == {"mine": True}


def test_two_writers_racing_for_one_name_one_wins_whole(tmp_path) -> None:
    """Both have checked the target and written their files; exactly one claims the name, with its sidecar."""
    barrier = threading.Barrier(2)
    results: dict[int, object] = {}

    def run(k: int) -> None:
        def sidecar(enc: dict) -> dict:
            barrier.wait(timeout=10)  # both are past the check and have written the image
            return {"writer": k}

        try:
            publish_image(tmp_path / "o.npy", np.full((4, 4), float(k), np.float32), sidecar)
            results[k] = "ok"
        except OutputExistsError as exc:
            results[k] = exc

    threads = [threading.Thread(target=run, args=(k,)) for k in (1, 2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(20)
    winners = [k for k, v in results.items() if v == "ok"]
    assert len(winners) == 1 and len(results) == 2
    k = winners[0]
    assert json.loads((tmp_path / "o.npy.json").read_text()) == {"writer": k}
    assert np.all(np.load(tmp_path / "o.npy") == k)  # image and sidecar from the same writer
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.npy", "o.npy.json"]


def test_a_full_disk_names_the_target_not_the_temporary_file(tmp_path) -> None:
    def full(tmp) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(OSError, match=r"the disk holding .* is full; nothing was written") as ei:
        publish([(tmp_path / "a.npy", full)])
    assert ".partial" not in str(ei.value)
    assert list(tmp_path.iterdir()) == []


def test_check_targets_names_the_problem(tmp_path) -> None:
    (tmp_path / "x.png").write_bytes(b"1")
    with pytest.raises(OutputExistsError, match="x.png exists"):
        check_targets([tmp_path / "x.png"])
    check_targets([tmp_path / "x.png"], overwrite=True)
    with pytest.raises(ValueError, match="does not exist"):
        check_targets([tmp_path / "missing" / "x.png"])
    (tmp_path / "d.png").mkdir()
    with pytest.raises(ValueError, match="is a folder"):
        check_targets([tmp_path / "d.png"])


def test_two_concurrent_renders_to_one_output(tmp_path) -> None:
    """Issue 15 item 2: two `fvr render -o o.npy` at once: one writes, the other exits 2 naming the file."""
    data = np.zeros((20, 20, 20), np.float32)
    data[5:15, 6:14, 4:16] = 1.0
    np.save(tmp_path / "v.npy", data)
    cmd = [
        sys.executable,
        "-m",
        "fvr_core.cli",
        str(tmp_path / "v.npy"),
        "-o",
        str(tmp_path / "o.npy"),
        "--size",
        "32",
        "--terms",
        "2",
        "--tau",
        "0.5",
    ]
    env = dict(os.environ, FVR_CACHE_DIR=str(tmp_path / "cache"))
    procs = [
        subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 2], outs
    err = next(e for p, (_, e) in zip(procs, outs) if p.returncode == 2)
    assert "o.npy" in err and ("exists" in err or "appeared" in err) and ".partial" not in err
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(("o", "."))) == ["o.npy", "o.npy.json"]


def test_window_unit_is_mm_of_water_for_ct_and_per_cent_of_the_maximum_otherwise() -> None:
    from fvr_core.transfer import default_floor

    floor = default_floor("HU", -1024.0)
    name, scale = window_unit("HU", floor, 5e5)
    assert name == "mm water" and scale == 1024.0
    # 100 mm of water (0 HU) through the floor of -1024 HU is a line integral of 1024 * 100: 100 mm
    assert (0.0 - floor) * 100.0 / scale == pytest.approx(100.0)
    # a scanner's padding below -1024 lowers the floor: water still counts 1 mm per mm
    deep = default_floor("HU", -3024.0)
    assert window_unit("hu", deep, 1.0) == ("mm water", 3024.0)
    assert window_unit("", 0.0, 250.0) == ("%", 2.5)  # 250 is 100 %
    assert window_unit("", 0.0, 0.0) == ("value·mm", 1.0)  # an empty image: no per-cent reference
    assert window_unit("HU", 10.0, 1.0) == ("value·mm", 1.0)  # a floor above water: no water reference
