"""Smoke tests of benchmarks/bench_engine.py and its baselines on tiny synthetic volumes (seconds).

They keep the benchmark from rotting (API drift in fvr_core, a broken table) and check that the scipy
baseline really renders the same projection as the FVR engine (same grid, orientation and units), so the
speed ratios the benchmark prints compare like with like.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
BENCH_DIR = ROOT / "benchmarks"
DATA_DIR = ROOT.parent / "shared" / "data"


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(BENCH_DIR))
    try:
        yield importlib.import_module("bench_engine")
    finally:
        if str(BENCH_DIR) in sys.path:
            sys.path.remove(str(BENCH_DIR))


@pytest.fixture(scope="module")
def blob():
    """Smooth blobs on a zero background (floor 0), anisotropic spacing, off-centre, not axis-symmetric."""
    from fvr_core import Volume

    shape = (34, 30, 26)
    ii, jj, kk = np.meshgrid(*(np.linspace(-1, 1, n) for n in shape), indexing="ij")
    data = 400.0 * np.exp(-((ii - 0.25) ** 2 + 2 * (jj + 0.1) ** 2 + (kk - 0.15) ** 2) / 0.06)
    data += 160.0 * np.exp(-((ii + 0.4) ** 2 + (jj - 0.35) ** 2 + (kk + 0.3) ** 2) / 0.02)
    # integers: a small exact value grid keeps the SVD basis cheap
    return Volume(np.round(data).astype(np.int16), spacing=(1.0, 1.25, 0.8), origin=(-12.0, 4.0, 30.0), name="blob")


def test_run_volume_and_table(bench, tmp_path):
    vol, _ = bench.load_volume("synthetic", scratch=tmp_path)
    res = bench.run_volume(
        vol,
        image_size=32,
        repeats=2,
        tf_repeats=3,
        vtk=False,
        source=bench.source_path("synthetic", None, tmp_path),
        scratch=tmp_path,
    )
    for key in (
        "preprocess_s",
        "peak_rss_gib",
        "fvr_view_preview_ms",
        "fvr_view_final_ms",
        "fvr_view_final_exact_ms",
        "refine_s",
        "reopen_s",
        "fvr_tf_ms",
        "scipy_view_ms",
        "scipy_tf_ms",
        "ratio_scipy_view",
        "ratio_scipy_tf",
        "agree_view_rel_l2",
        "agree_preclassified_rel_l2",
        "fvr_class_change_ms",
        "fvr_class_change_edges_ms",
        "ratio_depth_view",
        "ratio_depth_view_refined",
    ):
        assert np.isfinite(res[key]) and res[key] > 0, key
    assert res["reopen_from_cache"], "the second open must come from the cache the first one wrote"
    assert res["agree_view_rel_l2"] < 0.1  # the refined image is the projection scipy integrates
    phases = res["preprocess_phases"]
    assert sum(phases.values()) == pytest.approx(res["preprocess_s"], rel=0.05)
    assert res["final_shape"] == [32, 32] and res["preview_shape"] == [16, 16]
    assert res["peak_rss_gib"] >= res["rss_before_gib"] > 0
    assert set(res["fvr_final_parts"]) >= {"points_ms", "slice_ms", "fft_ms", "weight_ms"}
    assert res["agree_preclassified_rel_l2"] < 0.2  # the same picture (loose: 32 px, noisy volume)
    table = bench.format_table(
        {"synthetic": res},
        {"basis": "svd", "n_spectra": 9, "image_size": 32, "repeats": 2, "tf_repeats": 3, "host": "test"},
    )
    assert "synthetic" in table and "scipy/FVR TF change" in table and "n/a" in table
    assert "reopen to first image" in table
    assert "one of 4 colour classes changed" in table and "depth-cued / plain" in table


def test_scipy_baseline_is_the_fvr_projection(bench, blob):
    """With w = 1 and the Fourier basis (exact for w = 1) FVR and scipy differ only by interpolation (~3 %)."""
    from _baselines import SpatialRenderer, relative_l2

    from fvr_core import FourierRenderer, TransferFunction
    from fvr_core.views import named_view

    r = FourierRenderer(blob, basis="fourier", image_size=48)
    everything = TransferFunction.threshold(float(blob.data.min()) - 1.0)
    exact_mass = float((blob.data - r.floor).sum()) * blob.voxel_volume
    with SpatialRenderer(blob, r.floor) as sp:
        for rot in (named_view("anterior"), named_view("left"), bench.random_rotations(1, 3)[0]):
            frame = r.render(rot, everything)
            img = sp.render(frame.geometry, everything)
            assert img.shape == frame.image.shape
            assert relative_l2(frame.image, img) < 0.06  # trilinear vs band-limited interpolation
            mass = float(img.sum()) * frame.geometry.pixel_size**2  # line integrals in mm: mass is kept
            assert mass == pytest.approx(exact_mass, rel=0.02)
        # a wrong orientation would be far off: the blob is off-centre
        assert relative_l2(np.flipud(frame.image), img) > 0.3


def test_scipy_threshold_change_reuses_samples(blob):
    from _baselines import SpatialRenderer

    from fvr_core import FourierRenderer, TransferFunction

    r = FourierRenderer(blob, image_size=32)
    geo = r.geometry(np.eye(3))
    with SpatialRenderer(blob, r.floor, workers=2) as sp:
        sp.render(geo, TransferFunction.threshold(40.0))
        changed = sp.classify_sum(TransferFunction.threshold(120.0))
        fresh = sp.render(geo, TransferFunction.threshold(120.0))
        np.testing.assert_allclose(changed, fresh, rtol=1e-6)
        soft = sp.classify_sum(TransferFunction.threshold(120.0, soft=1e-9))  # the general path
        np.testing.assert_allclose(soft, fresh, rtol=1e-4, atol=1e-3)
        assert fresh.max() > 0 and fresh.min() >= 0


def test_vtk_baseline(bench, blob):
    pytest.importorskip("pyvista")
    from _baselines import VTKRayCaster

    from fvr_core import FourierRenderer, TransferFunction

    r = FourierRenderer(blob, image_size=48)
    rot = bench.random_rotations(1, 5)[0]
    frame = r.render(rot, TransferFunction.threshold(20.0))
    try:
        vt = VTKRayCaster(blob, 48, r.field_of_view, r.floor)
    except Exception as exc:  # no offscreen OpenGL at all on this machine
        pytest.skip(f"VTK offscreen rendering unavailable: {exc}")
    try:
        vt.set_threshold(20.0)
        img = vt.new_view(rot)
        assert img.shape[:2] == (48, 48)
        gray = img[..., :3].mean(axis=-1)
        assert gray.max() > 0
        assert np.corrcoef(gray.ravel(), frame.image.ravel())[0, 1] > 0.6  # same camera and field of view
        vt.threshold_change(80.0)
    finally:
        vt.close()


def test_cli_end_to_end(tmp_path):
    out = tmp_path / "res.json"
    proc = subprocess.run(
        [
            sys.executable,
            str(BENCH_DIR / "bench_engine.py"),
            "--volumes",
            "synthetic",
            "--repeats",
            "2",
            "--tf-repeats",
            "3",
            "--image-size",
            "32",
            "--no-vtk",
            "--json-out",
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "synthetic" in proc.stdout and "preprocess" in proc.stdout and "TF change" in proc.stdout
    res = json.loads(out.read_text())["results"]["synthetic"]
    assert res["fvr_tf_ms"] > 0 and res["peak_rss_gib"] > 0


@pytest.mark.skipif(not (DATA_DIR / "open_scivis" / "engine.nii.gz").exists(), reason="shared data not present")
def test_loads_real_volume(bench):
    vol, how = bench.load_volume("engine", DATA_DIR)
    assert vol.shape == (256, 256, 128)
    assert np.allclose(vol.spacing, 1.0)
    assert how
