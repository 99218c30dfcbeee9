"""`fvr render`: outputs, the JSON sidecar, and one-line errors with exit status 2."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from fvr_core.cli import main


@pytest.fixture()
def small_nrrd(tmp_path):
    import nrrd

    rng = np.random.default_rng(0)
    data = np.full((30, 26, 22), -1000, np.int16)
    data[8:22, 6:20, 5:17] = 40
    data[12:18, 10:16, 8:14] = 1500 + rng.integers(0, 50, (6, 6, 6))
    path = tmp_path / "vol.nrrd"
    nrrd.write(
        str(path),
        data,
        {
            "space": "left-posterior-superior",
            "space directions": np.diag([1.0, 1.0, 2.0]),
            "space origin": [0.0, 0.0, 0.0],
        },
    )
    return path


@pytest.mark.parametrize("ext", [".png", ".tif", ".npy"])
def test_render_writes_image_and_sidecar(small_nrrd, tmp_path, ext, capsys):
    out = tmp_path / f"img{ext}"
    assert (
        main([str(small_nrrd), "-o", str(out), "--tau", "300", "--view", "left", "--size", "64", "--terms", "3"]) == 0
    )
    side = json.loads((tmp_path / f"img{ext}.json").read_text())
    assert side["transfer_function"] == {"mode": "above", "lo": 300.0, "hi": None, "soft": 0.0}
    assert (
        side["t"] == 3 and side["basis"] == "svd" and side["value_floor"] == pytest.approx(-1024.0)
    )  # HU-like: CT floor
    geo = side["geometry"]
    assert np.allclose(geo["view_direction"], [-1, 0, 0])  # left view looks towards the patient's right
    assert geo["pixel_size_mm"] > 0 and len(geo["pixel00_world_mm"]) == 3
    assert {"image_relative_error", "paper_bound"} <= set(side["error_estimates"])
    if ext == ".npy":
        img = np.load(out)
        assert img.dtype == np.float32 and img.shape == (64, 64) and img.max() > 0
        # the CLI renders what the Python API renders with the same settings (refined: exact threshold)
        from fvr_core import FourierRenderer, TransferFunction, named_view
        from fvr_core.io import load_volume

        r = FourierRenderer(load_volume(small_nrrd), n_spectra=4, image_size=64)
        tf = TransferFunction.threshold(300.0)
        r.refine(tf)
        api = r.render(named_view("left"), tf).image
        assert np.allclose(img, api, rtol=0, atol=1e-5 * api.max())


def test_refuses_to_overwrite(small_nrrd, tmp_path, capsys):
    out = tmp_path / "a.png"
    out.write_bytes(b"keep me")
    assert main([str(small_nrrd), "-o", str(out), "--size", "32"]) == 2
    assert out.read_bytes() == b"keep me"
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert main([str(small_nrrd), "-o", str(out), "--size", "32", "--overwrite", "--terms", "2"]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    "args, msg",
    [
        (["--view", "sideways"], "invalid choice"),
        (["--tau", "abc"], "invalid float"),
        (["--view", "left", "--azimuth", "10"], "only one of"),
        (["--rotation", "1", "0", "0", "0", "1", "0", "0", "0", "-1"], "reflection"),
        (["--window", "100", "0"], "reversed"),
        (["--terms", "-1"], "--terms"),
    ],
)
def test_bad_arguments_one_line_exit_2(small_nrrd, tmp_path, args, msg, capsys):
    assert main([str(small_nrrd), "-o", str(tmp_path / "x.png"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 1 and msg in err[-1] and "Traceback" not in "\n".join(err)


def test_bad_file_one_line_exit_2(tmp_path):
    bad = tmp_path / "broken.nrrd"
    bad.write_bytes(b"NRRD0004\ntype: short\ndimension: 3\nsizes: 10 10 10\nencoding: raw\n\n" + b"\0" * 100)
    proc = subprocess.run(
        [sys.executable, "-m", "fvr_core.cli", str(bad), "-o", str(tmp_path / "o.png")], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "broken.nrrd" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "o.png").exists()


@pytest.mark.parametrize(
    "args, msg",
    [
        (["--floor", "nan"], "--floor must be a finite value"),
        (["--rotation", "nan", "0", "0", "0", "1", "0", "0", "0", "1"], "NaN or infinite"),
        (["--tau", "-inf"], "finite number"),
        (["--crop", "10", "5", "0", "26", "0", "22"], "--crop needs"),
        (["--downsample", "0"], "--downsample must be 1 or more"),
        (["--raw-shape", "4", "0", "4", "--raw-dtype", "uint8"], "--raw-shape must be three positive"),
        (["--raw-shape", "4", "4", "4", "--raw-dtype", "uint8", "--raw-spacing", "1", "0", "1"], "--raw-spacing"),
        (["--raw-shape", "4", "4", "4", "--raw-dtype", "uint8", "--raw-offset", "-3"], "--raw-offset"),
        (
            ["--raw-shape", "4", "4", "4", "--raw-dtype", "uint8", "--raw-spacing", "1", "1", "1e9"],
            "--raw-spacing must be three positive voxel sizes in mm, got 1 1 1e+09 "
            "(1e+09 mm is outside 1e-06..1e+06 mm",
        ),
        (
            ["--spacing", "0", "1", "1"],
            "--spacing must be three positive voxel sizes in mm, got 0 1 1 (0 is not positive)",
        ),
        (
            ["--spacing", "1", "-2", "1"],
            "--spacing must be three positive voxel sizes in mm, got 1 -2 1 (-2 is not positive)",
        ),
        (
            ["--spacing", "1", "1", "nan"],
            "--spacing must be three positive voxel sizes in mm, got 1 1 nan (nan is not a finite",
        ),
        (
            ["--spacing", "1", "1", "1e7"],
            "--spacing must be three positive voxel sizes in mm, got 1 1 1e+07 (1e+07 mm is outside",
        ),
        (["--spacing", "1", "1"], "argument --spacing: expected 3 arguments"),
        (["--spacing", "1", "1", "x"], "argument --spacing: invalid float value: 'x'"),
        (
            ["--spacing", "1", "1", "2", "--raw-spacing", "1", "1", "2"],
            "give the voxel size once: --spacing or --raw-spacing",
        ),
        (["--raw-spacing", "1", "1", "2"], "--raw-spacing is for headerless raw files"),
        (["--raw-orientation", "LPI"], "--raw-orientation is for headerless raw files"),
    ],
)
def test_more_bad_arguments_name_the_option(small_nrrd, tmp_path, args, msg, capsys):
    assert main([str(small_nrrd), "-o", str(tmp_path / "x.png"), "--size", "32", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0], err
    assert not (tmp_path / "x.png").exists()


def test_negative_numbers_in_exponent_form_are_values(small_nrrd, tmp_path, capsys):
    # argparse alone reads "-1e3" as an option ("expected one argument")
    assert (
        main(
            [
                str(small_nrrd),
                "-o",
                str(tmp_path / "x.npy"),
                "--size",
                "32",
                "--terms",
                "2",
                "--floor",
                "-1.1e3",
                "--tau",
                "-5e2",
            ]
        )
        == 0
    )
    side = json.loads((tmp_path / "x.npy.json").read_text())
    assert side["value_floor"] == -1100.0 and side["transfer_function"]["lo"] == -500.0


def test_rotation_typed_to_three_decimals_is_accepted(small_nrrd, tmp_path, capsys):
    r = ["0.707", "0", "0.707", "0", "1", "0", "-0.707", "0", "0.707"]
    assert main([str(small_nrrd), "-o", str(tmp_path / "x.npy"), "--size", "32", "--terms", "2", "--rotation", *r]) == 0
    geo = json.loads((tmp_path / "x.npy.json").read_text())["geometry"]
    assert np.allclose(geo["view_direction"], [np.sqrt(0.5), 0, np.sqrt(0.5)], atol=1e-9)  # re-orthonormalised
    # a matrix that is not a rotation is still refused
    assert (
        main(
            [
                str(small_nrrd),
                "-o",
                str(tmp_path / "y.npy"),
                "--rotation",
                "1",
                "0",
                "0",
                "0",
                "1",
                "0",
                "0",
                "0.9",
                "1",
            ]
        )
        == 2
    )


def test_output_targets_checked_before_rendering(small_nrrd, tmp_path, capsys):
    (tmp_path / "a.png.json").mkdir()  # the sidecar's name is taken by a folder
    assert main([str(small_nrrd), "-o", str(tmp_path / "a.png"), "--size", "32", "--overwrite"]) == 2
    assert "a.png.json is a folder" in capsys.readouterr().err
    assert not (tmp_path / "a.png").exists()  # no image without its sidecar
    (tmp_path / "b.png").mkdir()
    assert main([str(small_nrrd), "-o", str(tmp_path / "b.png"), "--size", "32", "--overwrite"]) == 2
    assert "b.png is a folder" in capsys.readouterr().err
    assert main([str(small_nrrd), "-o", "", "--size", "32"]) == 2
    assert "-o needs an image file name" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png.json", "b.png", "vol.nrrd"]  # no partial files


def test_nothing_kept_warns_and_writes_valid_json(small_nrrd, tmp_path, capsys):
    out = tmp_path / "x.png"
    assert main([str(small_nrrd), "-o", str(out), "--size", "32", "--terms", "2", "--tau", "5000"]) == 0
    captured = capsys.readouterr()
    assert "keeps no voxel" in captured.err and "undefined" in captured.out
    side = json.loads((tmp_path / "x.png.json").read_text())  # strict JSON: no Infinity / NaN
    assert (
        side["error_estimates"]["image_relative_error"] is None and "keeps no voxel" in side["error_estimates"]["note"]
    )


def test_tiff_keeps_negative_values(small_nrrd, tmp_path, capsys):
    import tifffile

    assert (
        main(
            [
                str(small_nrrd),
                "-o",
                str(tmp_path / "x.npy"),
                "--size",
                "32",
                "--terms",
                "2",
                "--quality",
                "preview",
                "--tau",
                "1000",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                str(small_nrrd),
                "-o",
                str(tmp_path / "x.tif"),
                "--size",
                "32",
                "--terms",
                "2",
                "--quality",
                "preview",
                "--tau",
                "1000",
            ]
        )
        == 0
    )
    img = np.load(tmp_path / "x.npy")
    assert img.min() < 0  # preview ringing of a hard threshold
    enc = json.loads((tmp_path / "x.tif.json").read_text())["file_encoding"]
    back = enc["offset"] + enc["scale"] * tifffile.imread(tmp_path / "x.tif").astype(float)
    assert np.abs(back - img).max() <= enc["scale"]  # value = offset + pixel * scale, to one step


def test_crop_and_downsample_reach_the_loader(small_nrrd, tmp_path, capsys):
    assert (
        main(
            [
                str(small_nrrd),
                "-o",
                str(tmp_path / "x.npy"),
                "--size",
                "32",
                "--terms",
                "2",
                "--crop",
                "4",
                "24",
                "0",
                "26",
                "2",
                "20",
                "--downsample",
                "2",
            ]
        )
        == 0
    )
    vol = json.loads((tmp_path / "x.npy.json").read_text())["volume"]
    assert vol["shape"] == [10, 13, 9] and vol["spacing_mm"] == [2.0, 2.0, 4.0]


def test_load_warnings_are_one_line_each(tmp_path, capsys):
    data = np.zeros((8, 8, 8), np.float32)
    data[2:6, 2:6, 2:6] = 200
    data[0, 0, 0] = np.nan  # replaced by the smallest value, with a VolumeLoadWarning
    path = tmp_path / "withnan.npy"
    np.save(path, data)
    assert main([str(path), "-o", str(tmp_path / "x.png"), "--size", "32", "--terms", "2"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err and all(line.startswith("fvr render: warning: ") for line in err), err


def test_unexpected_errors_are_one_line(small_nrrd, tmp_path, capsys, monkeypatch):
    import fvr_core.cli as cli

    def broken(*a, **k):  # a bug deep inside (not bad input): still no traceback for the user
        raise IndexError("boolean index did not match")

    monkeypatch.setattr(cli, "FourierRenderer", broken)
    assert main([str(small_nrrd), "-o", str(tmp_path / "x.png"), "--size", "32"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "IndexError" in err[0] and "bug" in err[0]


@pytest.fixture()
def small_npy(tmp_path):
    data = np.zeros((12, 10, 8), np.int16)
    data[3:9, 2:8, 2:6] = 200
    path = tmp_path / "x.npy"
    np.save(path, data)
    return path


def test_spacing_reaches_the_loader_and_the_sidecar(small_npy, tmp_path, capsys):
    out = tmp_path / "out.png"
    assert main([str(small_npy), "-o", str(out), "--size", "32", "--terms", "2", "--spacing", "1", "1", "2"]) == 0
    assert out.is_file()
    vol = json.loads((tmp_path / "out.png.json").read_text())["volume"]
    assert vol["spacing_mm"] == [1.0, 1.0, 2.0] and vol["shape"] == [12, 10, 8]
    assert "warning" not in capsys.readouterr().err  # the spacing is given: nothing assumed


def test_numpy_file_without_spacing_warns_how_to_give_it(small_npy, tmp_path, capsys):
    assert main([str(small_npy), "-o", str(tmp_path / "out.png"), "--size", "32", "--terms", "2"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "fvr render: warning: x.npy: 1 mm isotropic voxel spacing was assumed because a .npy file stores none; give "
        "the real spacing (mm along i, j, k) with load_volume(path, spacing=(si, sj, sk)) in Python, --spacing SI SJ "
        "SK on the command line"
    ]
    assert json.loads((tmp_path / "out.png.json").read_text())["volume"]["spacing_mm"] == [1.0, 1.0, 1.0]


def test_spacing_replaces_the_files_before_downsampling(small_nrrd, tmp_path, capsys):
    assert (
        main(
            [
                str(small_nrrd),
                "-o",
                str(tmp_path / "x.npy"),
                "--size",
                "32",
                "--terms",
                "2",
                "--spacing",
                "0.5",
                "0.5",
                "3",
                "--downsample",
                "2",
            ]
        )
        == 0
    )  # the file says 1 1 2
    vol = json.loads((tmp_path / "x.npy.json").read_text())["volume"]
    assert vol["shape"] == [15, 13, 11] and vol["spacing_mm"] == [1.0, 1.0, 6.0]


def test_spacing_replaces_a_guessed_raw_files(tmp_path, capsys):
    """A raw file whose name gives its layout takes --spacing (--raw-spacing needs --raw-shape/--raw-dtype)."""
    data = np.zeros((10, 9, 8), np.uint8)
    data[2:8, 2:7, 2:6] = 200
    path = tmp_path / "scan_10x9x8_uint8.raw"
    path.write_bytes(data.tobytes(order="F"))
    assert (
        main(
            [str(path), "-o", str(tmp_path / "x.npy"), "--size", "32", "--terms", "2", "--spacing", "0.5", "0.5", "1.5"]
        )
        == 0
    )
    assert json.loads((tmp_path / "x.npy.json").read_text())["volume"]["spacing_mm"] == [0.5, 0.5, 1.5]


def test_default_threshold_is_the_viewers(tmp_path, capsys):
    """Without --tau, fvr render used the middle of the value range while the viewer opened the same file at
    Otsu's threshold: two different images of one file by default. Both now use fvr_core.default_threshold."""
    data = np.full((24, 24, 24), 10, np.uint8)
    data[6:18, 6:18, 6:18] = 100  # object
    data[10:14, 10:14, 10:14] = 120  # a small denser core: Otsu splits it from the object, mid-range (65) not
    path = tmp_path / "obj.npy"
    np.save(path, data)
    out = tmp_path / "o.npy"
    assert main([str(path), "-o", str(out), "--spacing", "1", "1", "1", "--size", "32", "--terms", "3"]) == 0
    tau = json.loads((tmp_path / "o.npy.json").read_text())["transfer_function"]["lo"]
    assert 100 < tau <= 120

    from fvr_core import FourierRenderer, default_threshold
    from fvr_core.io import load_volume

    r = FourierRenderer(load_volume(path, spacing=(1, 1, 1)), n_spectra=4, image_size=32)
    assert default_threshold(r.grid.values, r.hist, r.floor, r.volume.units) == tau


def test_int8_raw_files_render(tmp_path, capsys):
    """--raw-dtype offered int8, but the loader refused it with an error naming RawParams.dtype."""
    data = np.zeros((20, 18, 16), np.int8)
    data[5:15, 4:14, 4:12] = 100
    data[8:12, 7:11, 6:10] = -50
    path = tmp_path / "signed.raw"
    path.write_bytes(data.tobytes(order="F"))
    out = tmp_path / "s.npy"
    assert (
        main(
            [
                str(path),
                "-o",
                str(out),
                "--raw-shape",
                "20",
                "18",
                "16",
                "--raw-dtype",
                "int8",
                "--tau",
                "50",
                "--size",
                "32",
                "--terms",
                "3",
            ]
        )
        == 0
    )
    assert np.load(out).max() > 0


def test_raw_data_without_a_spacing_warn(tmp_path, capsys):
    data = np.zeros((12, 10, 8), np.uint8)
    data[3:9, 3:7, 2:6] = 200
    path = tmp_path / "blob.bin"
    path.write_bytes(data.tobytes(order="F"))
    args = [
        str(path),
        "-o",
        str(tmp_path / "b.npy"),
        "--raw-shape",
        "12",
        "10",
        "8",
        "--raw-dtype",
        "uint8",
        "--tau",
        "100",
        "--size",
        "32",
        "--terms",
        "2",
        "--overwrite",
    ]
    assert main(args) == 0
    assert "no --raw-spacing: 1 mm isotropic voxel spacing was assumed" in capsys.readouterr().err
    assert main(args + ["--raw-spacing", "1", "1", "2"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_a_second_render_of_a_file_comes_from_the_cache_and_matches(tmp_path, capsys):
    import nrrd

    data = np.full((24, 22, 20), -1000, np.int16)
    data[5:19, 4:18, 3:17] = 200 + np.random.default_rng(77).integers(0, 900, (14, 14, 14))
    path = tmp_path / "cached.nrrd"
    nrrd.write(str(path), data, {"space": "left-posterior-superior", "space directions": np.eye(3)})
    sides, images = [], []
    for name in ("first.npy", "second.npy"):
        assert main([str(path), "-o", str(tmp_path / name), "--tau", "500", "--size", "48"]) == 0
        sides.append(json.loads((tmp_path / f"{name}.json").read_text()))
        images.append(np.load(tmp_path / name))
    assert [s["spectra"]["from_cache"] for s in sides] == [False, True]
    assert sides[1]["spectra"]["storage"] == "int16"
    np.testing.assert_allclose(images[1], images[0], rtol=0, atol=1e-6 * images[0].max())


def test_soft_and_outputs_are_checked_before_loading(tmp_path, capsys, monkeypatch):
    """Issue 15 item 10: a bad --soft or an unwritable output fails at once, not after load and preprocessing."""
    import fvr_core.io as fio

    def no_loading(*a, **k):
        raise AssertionError("the volume was loaded before the arguments were checked")

    monkeypatch.setattr(fio, "load_volume", no_loading)
    vol = tmp_path / "missing.nrrd"  # never opened: the checks come first
    assert main([str(vol), "-o", str(tmp_path / "x.png"), "--soft", "-5"]) == 2
    assert "soft" in capsys.readouterr().err
    assert main([str(vol), "-o", str(tmp_path / "no" / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "the output folder" in err and "does not exist" in err


def test_series_on_a_file_that_is_not_dicom_is_refused(small_nrrd, tmp_path, capsys):
    assert main([str(small_nrrd), "-o", str(tmp_path / "x.png"), "--size", "32", "--series", "1.2.3"]) == 2
    err = capsys.readouterr().err
    assert "--series chooses a DICOM series" in err and "NRRD" in err and "drop --series" in err
    assert not (tmp_path / "x.png").exists()


def test_a_closed_stdout_does_not_fail_a_finished_render(small_nrrd, tmp_path):
    """`fvr render ... > /dev/full`: the files are written, so the exit status is 0."""
    out = tmp_path / "x.npy"
    with open("/dev/full", "w") as full:
        proc = subprocess.run(
            [sys.executable, "-m", "fvr_core.cli", str(small_nrrd), "-o", str(out), "--size", "32", "--terms", "2"],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            env={**__import__("os").environ, "FVR_CACHE": "off"},
        )
    assert proc.returncode == 0, proc.stderr
    assert out.exists() and (tmp_path / "x.npy.json").exists()


def test_every_python_warning_is_one_line(small_nrrd, tmp_path, capsys, monkeypatch):
    """Issue 15 item 11: warnings other than the loader's reached stderr with file, line and source line."""
    import warnings

    import fvr_core.cli as cli

    real = cli.FourierRenderer

    def warning_renderer(*args, **kwargs):
        warnings.warn("overflow encountered\n  in multiply", RuntimeWarning, stacklevel=1)
        return real(*args, **kwargs)

    monkeypatch.setattr(cli, "FourierRenderer", warning_renderer)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert main([str(small_nrrd), "-o", str(tmp_path / "x.npy"), "--size", "32", "--terms", "2"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == ["fvr render: warning: overflow encountered in multiply"], err


def test_a_floor_above_the_data_minimum_is_refused_in_one_line(small_nrrd, tmp_path, capsys):
    """Issue 14: a floor inside the value range dropped the voxels below it without a word."""
    assert main([str(small_nrrd), "-o", str(tmp_path / "x.npy"), "--size", "32", "--floor", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the floor 0.0 is above the smallest value -1000.0" in err[0], err
    assert not (tmp_path / "x.npy").exists()


def test_raw_orientation_sets_the_patient_directions(tmp_path, capsys):
    """Issue 17: ``--raw-orientation`` gives a raw file the raw dialog's orientations. LPI (first slice superior)
    shows the anterior view upside down compared with LPS; without it the orientation is not known (sidecar),
    as for a .npy file, which stores no orientation either."""
    data = np.zeros((16, 14, 20), np.uint8)
    data[4:12, 4:10, 3:8] = 200  # a block near the first slices
    path = tmp_path / "block.raw"
    path.write_bytes(data.tobytes(order="F"))
    raw = ["--raw-shape", "16", "14", "20", "--raw-dtype", "uint8", "--raw-spacing", "1", "1", "1"]
    images, known = {}, {}
    for code in ("LPS", "lpi", "unknown"):
        out = tmp_path / f"{code}.npy"
        assert main([str(path), "-o", str(out), "--size", "32", "--terms", "2", "--tau", "100", *raw,
                     "--raw-orientation", code]) == 0  # fmt: skip
        images[code.upper()] = np.load(out)
        known[code.upper()] = json.loads((tmp_path / f"{code}.npy.json").read_text())["volume"]["orientation_known"]
    assert known == {"LPS": True, "LPI": True, "UNKNOWN": False}
    rows = lambda im: np.flatnonzero(im.sum(axis=1) > 0.5 * im.sum(axis=1).max())  # noqa: E731
    assert rows(images["LPS"]).mean() > 16 > rows(images["LPI"]).mean()  # the block at the feet / at the head
    np.testing.assert_allclose(images["LPI"], images["LPS"][::-1], atol=1e-3 * images["LPS"].max())
    np.save(tmp_path / "block.npy", data)
    assert main([str(tmp_path / "block.npy"), "-o", str(tmp_path / "n.npy"), "--size", "32", "--terms", "2"]) == 0
    assert json.loads((tmp_path / "n.npy.json").read_text())["volume"]["orientation_known"] is False
    assert main([str(path), "-o", str(tmp_path / "b.png"), *raw, "--raw-orientation", "LPX"]) == 2
    assert "--raw-orientation: invalid choice: 'LPX'" in capsys.readouterr().err
