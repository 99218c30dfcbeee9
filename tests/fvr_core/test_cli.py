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
    nrrd.write(str(path), data, {"space": "left-posterior-superior", "space directions": np.diag([1.0, 1.0, 2.0]),
                                 "space origin": [0.0, 0.0, 0.0]})
    return path


@pytest.mark.parametrize("ext", [".png", ".tif", ".npy"])
def test_render_writes_image_and_sidecar(small_nrrd, tmp_path, ext, capsys):
    out = tmp_path / f"img{ext}"
    assert main([str(small_nrrd), "-o", str(out), "--tau", "300", "--view", "left", "--size", "64", "--terms", "3"]) == 0
    side = json.loads((tmp_path / f"img{ext}.json").read_text())
    assert side["transfer_function"] == {"mode": "above", "lo": 300.0, "hi": None, "soft": 0.0}
    assert side["t"] == 3 and side["basis"] == "svd" and side["value_floor"] == pytest.approx(-1024.0)  # HU-like: CT floor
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


@pytest.mark.parametrize("args, msg", [
    (["--view", "sideways"], "invalid choice"),
    (["--tau", "abc"], "invalid float"),
    (["--view", "left", "--azimuth", "10"], "only one of"),
    (["--rotation", "1", "0", "0", "0", "1", "0", "0", "0", "-1"], "reflection"),
    (["--window", "100", "0"], "reversed"),
    (["--terms", "-1"], "--terms"),
])
def test_bad_arguments_one_line_exit_2(small_nrrd, tmp_path, args, msg, capsys):
    assert main([str(small_nrrd), "-o", str(tmp_path / "x.png"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 1 and msg in err[-1] and "Traceback" not in "\n".join(err)


def test_bad_file_one_line_exit_2(tmp_path):
    bad = tmp_path / "broken.nrrd"
    bad.write_bytes(b"NRRD0004\ntype: short\ndimension: 3\nsizes: 10 10 10\nencoding: raw\n\n" + b"\0" * 100)
    proc = subprocess.run([sys.executable, "-m", "fvr_core.cli", str(bad), "-o", str(tmp_path / "o.png")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "broken.nrrd" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "o.png").exists()
