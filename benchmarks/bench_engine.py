#!/usr/bin/env python
"""Performance benchmark of the FVR engine against a spatial-domain (scipy) and a VTK CPU ray-cast renderer.

    python benchmarks/bench_engine.py [--volumes engine bonsai head] [--repeats N] [--image-size 256]

Each volume runs in a fresh subprocess (so its peak RSS is that volume's own), which loads the volume,
builds the FourierRenderer (timed; VmHWM read right after), then times, at the same final image size:
FVR new views (preview and final, distinct random rotations), FVR transfer-function changes (same view,
new thresholds), the scipy baseline on the very same image grids (Frame.geometry), and VTK's
vtkFixedPointVolumeRayCastMapper (additive blend, offscreen). The parent prints one table with the medians,
the speed ratios and PASS/FAIL against the targets. See benchmarks/README.md for the columns.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from _baselines import SpatialRenderer, VTKRayCaster, relative_l2  # noqa: E402

from fvr_core import FourierRenderer, TransferFunction, Volume  # noqa: E402
from fvr_core.views import quaternion_to_matrix  # noqa: E402

DATA_DIR = Path(os.environ.get("FVR_DATA_DIR", ROOT.parent / "shared" / "data"))

#: name -> (path under DATA_DIR, value units, short description)
VOLUMES: dict[str, tuple[str | None, str, str]] = {
    "engine": ("open_scivis/engine.nii.gz", "", "GE engine CT, 256x256x128 uint8"),
    "bonsai": ("open_scivis/bonsai.nii.gz", "", "bonsai CT, 256^3 uint8"),
    "head": ("visible_human_female_head_512x512x234_HU.nrrd", "HU", "Visible Human female head CT, 512x512x234 HU"),
    "synthetic": (None, "", "synthetic 40x36x30 blobs, anisotropic spacing (smoke test)"),
}
DEFAULT_VOLUMES = ("engine", "bonsai", "head")

#: (result key, comparison, limit, unit, volume it applies to, description)
TARGETS = [
    ("preprocess_s", "<=", 10.0, "s", "bonsai", "preprocessing"),
    ("fvr_view_preview_ms", "<=", 25.0, "ms", "bonsai", "new view, preview"),
    ("fvr_view_final_ms", "<=", 60.0, "ms", "bonsai", "new view, final"),
    ("fvr_tf_ms", "<=", 5.0, "ms", "bonsai", "TF change"),
    ("ratio_scipy_view", ">=", 20.0, "x", "bonsai", "vs scipy, new view"),
    ("ratio_scipy_tf", ">=", 200.0, "x", "bonsai", "vs scipy, TF change"),
    ("ratio_vtk_view", ">", 1.0, "x", "bonsai", "vs VTK, new view (FVR preview)"),
    ("ratio_vtk_tf", ">=", 10.0, "x", "bonsai", "vs VTK, TF change"),
    ("peak_rss_gib", "<=", 12.0, "GiB", "head", "peak memory"),
]


# ------------------------------------------------------------------------------------------------ loading
def synthetic_volume(shape: tuple[int, int, int] = (40, 36, 30), seed: int = 0) -> Volume:
    """A small int16 volume (two blobs and a slab, values 0..~190) with anisotropic spacing, for smoke tests.

    Integer values keep the engine's value grid (and its SVD) small, so the smoke test stays fast.
    """
    rng = np.random.default_rng(seed)
    ii, jj, kk = np.meshgrid(*(np.linspace(-1, 1, n) for n in shape), indexing="ij")
    data = 100.0 * np.exp(-((ii - 0.2) ** 2 + jj**2 + (kk + 0.1) ** 2) / 0.15)
    data += 60.0 * np.exp(-((ii + 0.4) ** 2 + (jj - 0.3) ** 2 + (kk - 0.3) ** 2) / 0.05)
    data += 30.0 * (np.abs(kk + 0.5) < 0.15) * (np.abs(ii) < 0.7)
    data += rng.normal(0.0, 2.0, shape)
    return Volume(np.clip(np.round(data), 0, None).astype(np.int16), spacing=(1.0, 1.2, 0.9), origin=(-20.0, 5.0, 30.0),
                  name="synthetic")


def _volume_from_nifti(path: Path) -> Volume:
    import nibabel as nib

    img = nib.load(str(path))
    data = np.asanyarray(img.dataobj)
    if data.ndim == 4 and data.shape[3] == 1:
        data = data[..., 0]
    ras_to_lps = np.diag([-1.0, -1.0, 1.0])
    a = ras_to_lps @ img.affine[:3, :3]
    spacing = np.linalg.norm(a, axis=0)
    return Volume(data, spacing=tuple(spacing), origin=tuple(ras_to_lps @ img.affine[:3, 3]),
                  direction=a / spacing, name=path.name)


def _volume_from_nrrd(path: Path) -> Volume:
    import nrrd

    data, header = nrrd.read(str(path))  # index order: axis 0 = i (fastest in the file)
    sd = np.asarray(header.get("space directions", np.eye(3)), dtype=float)  # rows: world step of i, j, k
    spacing = np.linalg.norm(sd, axis=1)
    origin = np.asarray(header.get("space origin", np.zeros(3)), dtype=float)
    space = str(header.get("space", "left-posterior-superior")).lower()
    flip = np.diag([-1.0, -1.0, 1.0]) if space in ("right-anterior-superior", "ras") else np.eye(3)
    return Volume(data, spacing=tuple(spacing), origin=tuple(flip @ origin), direction=flip @ (sd / spacing[:, None]).T,
                  name=path.name)


def load_volume(name: str, data_dir: Path | None = None) -> tuple[Volume, str]:
    """(Volume, loader used) for a benchmark volume name; ``synthetic`` needs no data."""
    if name not in VOLUMES:
        raise SystemExit(f"unknown volume {name!r}; choose from {', '.join(VOLUMES)}")
    rel, units, _ = VOLUMES[name]
    if rel is None:
        return synthetic_volume(), "synthetic"
    path = Path(data_dir or DATA_DIR) / rel
    if not path.exists():
        raise SystemExit(f"{path} not found: set FVR_DATA_DIR to the shared data folder")
    vol, how = None, ""
    try:
        from fvr_core.io import load_volume as project_loader  # may not exist yet
    except ImportError:
        project_loader = None
    if project_loader is not None:
        try:
            loaded = project_loader(path)
            vol = loaded if isinstance(loaded, Volume) else getattr(loaded, "volume", None)
            how = "fvr_core.io.load_volume"
        except Exception as exc:  # a loader in progress must not break the benchmark
            print(f"[bench] fvr_core.io.load_volume failed on {path.name} ({exc}); using nibabel/pynrrd",
                  file=sys.stderr)
            vol = None
    if not isinstance(vol, Volume):
        vol = _volume_from_nrrd(path) if path.suffix == ".nrrd" else _volume_from_nifti(path)
        how = "pynrrd" if path.suffix == ".nrrd" else "nibabel"
    if units and not vol.units:
        vol = vol.replace(units=units)
    return vol, how


# ------------------------------------------------------------------------------------------------ helpers
def random_rotations(n: int, seed: int) -> list[np.ndarray]:
    """n rotations uniform on SO(3) (normalised Gaussian quaternions)."""
    rng = np.random.default_rng(seed)
    return [quaternion_to_matrix(q) for q in rng.normal(size=(n, 4))]


def threshold_values(value_range: tuple[float, float], n: int, seed: int) -> list[float]:
    """n distinct thresholds in the lower-middle part of the value range (where users set them)."""
    lo, hi = value_range
    rng = np.random.default_rng(seed)
    return [float(t) for t in rng.uniform(lo + 0.1 * (hi - lo), lo + 0.6 * (hi - lo), n)]


def reference_threshold(value_range: tuple[float, float]) -> float:
    lo, hi = value_range
    return float(lo + 0.3 * (hi - lo))


def median(xs) -> float:
    xs = [float(x) for x in xs]
    return float(statistics.median(xs)) if xs else float("nan")


def p90(xs) -> float:
    xs = [float(x) for x in xs]
    return float(np.percentile(xs, 90)) if xs else float("nan")


def memory_status() -> dict:
    """Current and peak resident set size of this process in GiB (/proc/self/status, else ru_maxrss)."""
    out = {}
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                key, _, rest = line.partition(":")
                if key in ("VmRSS", "VmHWM"):
                    out[key] = int(rest.split()[0]) * 1024 / 2**30
    except OSError:
        pass
    if "VmHWM" not in out:
        kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        out["VmHWM"] = kb * (1 if sys.platform == "darwin" else 1024) / 2**30  # bytes on macOS
        out.setdefault("VmRSS", float("nan"))
    return out


def load_average() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def cpu_snapshot() -> tuple[float, float, float]:
    """(wall s, machine busy CPU s incl. steal from /proc/stat, this process's CPU s)."""
    busy = float("nan")
    try:
        f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
        busy = (f[0] + f[1] + f[2] + f[5] + f[6] + (f[7] if len(f) > 7 else 0)) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        pass
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return time.perf_counter(), busy, ru.ru_utime + ru.ru_stime


def others_cores(start: tuple[float, float, float]) -> float:
    """Average number of cores used by other processes (and hypervisor steal) since ``start``."""
    end = cpu_snapshot()
    wall = end[0] - start[0]
    return max(0.0, ((end[1] - start[1]) - (end[2] - start[2])) / wall) if wall > 0 else float("nan")


def _ms(t0: float) -> float:
    return 1e3 * (time.perf_counter() - t0)


def warm_up_kernels(basis: str, n_spectra: int, like: np.ndarray | None = None) -> None:
    """Load (or compile) the numba kernels on a tiny volume, so JIT time is not counted as preprocessing.

    numba specialises on dtype and memory layout, so the tiny volume copies those of ``like``.
    """
    small = synthetic_volume((12, 12, 12))
    if like is not None:
        data = small.data.astype(like.dtype)
        if like.flags.f_contiguous and not like.flags.c_contiguous:
            data = np.asfortranarray(data)
        elif not like.flags.c_contiguous:
            data = np.zeros((24, 24, 24), like.dtype)[::2, ::2, ::2]
            data[...] = small.data.astype(like.dtype)
        small = small.replace(data=data)
    r = FourierRenderer(small, basis=basis, n_spectra=n_spectra, image_size=16)
    tf = TransferFunction.threshold(50.0)
    for q in ("preview", "final"):
        r.render(np.eye(3), tf, quality=q)


# ------------------------------------------------------------------------------------------------- timing
def bench_fvr_views(renderer: FourierRenderer, rotations: list[np.ndarray], transfer: TransferFunction,
                    quality: str, image_size: int) -> tuple[list[float], dict, list]:
    """Wall ms of each new view (distinct rotations), the median of each Frame.timings entry, the frames."""
    renderer.render(random_rotations(1, 12345)[0], transfer, quality=quality, image_size=image_size)  # plans
    walls, frames = [], []
    for r in rotations:
        t0 = time.perf_counter()
        frame = renderer.render(r, transfer, quality=quality, image_size=image_size)
        walls.append(_ms(t0))
        assert frame.resliced, "a new rotation must reslice"
        frames.append(frame)
    keys = ("points_ms", "slice_ms", "fft_ms", "weight_ms", "total_ms")
    parts = {k: median(f.timings.get(k, np.nan) for f in frames) for k in keys}
    return walls, parts, frames


def bench_fvr_tf(renderer: FourierRenderer, rotation: np.ndarray, taus: list[float],
                 image_size: int) -> tuple[list[float], list]:
    """Wall ms of each transfer-function change on an already sliced view, and the frames.

    Like the viewer, which shows a frame and drops the one before, the loop lets each frame go once the next
    is rendered; what it keeps for the scipy comparison is a copy made outside the timing. (Holding on to
    the frames themselves would make every frame's image fresh memory from the kernel: 64 page faults,
    +75 us on a 256^2 image, about a third of a threshold change.)
    """
    walls, frames = [], []
    renderer.render(rotation, TransferFunction.threshold(taus[0]), quality="final", image_size=image_size)
    for tau in taus:
        tf = TransferFunction.threshold(tau)
        t0 = time.perf_counter()
        frame = renderer.render(rotation, tf, quality="final", image_size=image_size)
        walls.append(_ms(t0))
        assert not frame.resliced, "the same rotation must not reslice"
        frames.append(dataclasses.replace(frame, image=frame.image.copy()))
        del frame
    return walls, frames


def bench_scipy(volume: Volume, floor: float, final_frames: list, transfer: TransferFunction,
                taus: list[float], tf_frames: list) -> dict:
    """scipy baseline on the FVR frames' own grids; the last frame's view is the one of ``tf_frames``."""
    res: dict = {}
    with SpatialRenderer(volume, floor) as sp:
        res["scipy_workers"] = sp.workers
        res["scipy_steps"] = sp.n_steps(final_frames[0].geometry)
        res["scipy_step_mm"] = sp.step
        walls, errs = [], []
        for frame in final_frames:
            t0 = time.perf_counter()
            img = sp.render(frame.geometry, transfer)
            walls.append(_ms(t0))
            errs.append(relative_l2(frame.image, img))
        res["scipy_view_ms"] = median(walls)
        res["scipy_view_all_ms"] = walls
        res["agree_view_rel_l2"] = median(errs)
        res["agree_view_rel_l2_max"] = max(errs)
        last = final_frames[-1]
        res["agree_preclassified_rel_l2"] = relative_l2(last.image, sp.render_preclassified(last.geometry, transfer))
        walls, errs = [], []
        for tau, frame in zip(taus, tf_frames):
            t0 = time.perf_counter()
            img = sp.classify_sum(TransferFunction.threshold(tau))
            walls.append(_ms(t0))
            errs.append(relative_l2(frame.image, img))
        res["scipy_tf_ms"] = median(walls)
        res["agree_tf_rel_l2"] = median(errs)
    return res


def bench_vtk(volume: Volume, image_size: int, fov: float, floor: float, rotations: list[np.ndarray],
              tau_ref: float, taus: list[float], fvr_last_image: np.ndarray | None = None) -> dict:
    res: dict = {}
    t0 = time.perf_counter()
    vt = VTKRayCaster(volume, image_size, fov, floor)
    try:
        vt.set_threshold(tau_ref)
        vt.set_view(random_rotations(1, 777)[0])
        vt.render()  # first render: mapper setup (scalar conversion, space-leaping tables)
        res["vtk_setup_s"] = time.perf_counter() - t0
        res["vtk_window"] = vt.window_class
        res["vtk_threads"] = vt.threads
        res["vtk_display"] = os.environ.get("DISPLAY") or ""
        vt.new_view(random_rotations(1, 778)[0])
        walls = []
        for r in rotations:
            t0 = time.perf_counter()
            img = vt.new_view(r)
            walls.append(_ms(t0))
        res["vtk_view_ms"] = median(walls)
        gray = np.asarray(img, dtype=np.float64)[..., :3].mean(axis=-1)
        if fvr_last_image is not None and gray.shape == fvr_last_image.shape and gray.std() > 0:
            res["vtk_fvr_correlation"] = float(np.corrcoef(gray.ravel(), fvr_last_image.ravel())[0, 1])
        walls = []
        for tau in taus:
            t0 = time.perf_counter()
            vt.threshold_change(tau)
            walls.append(_ms(t0))
        res["vtk_tf_ms"] = median(walls)
    finally:
        vt.close()
    return res


def preprocess_phases(stamps: list[tuple[float, str]], t_start: float, t_end: float,
                      spectra_s: float) -> dict:
    """Split the constructor's wall time using its progress messages (best effort; NaN if they change).

    basis: value grid, histogram and basis (before the spectra); fill: allocating and filling the padded basis
    volumes; fft: the 3-D FFTs; rest: error estimator and the remainder.
    """
    out = dict.fromkeys(("basis_s", "fill_s", "fft_s", "rest_s"), float("nan"))
    build = [t for t, m in stamps if m.startswith("building")]
    fft = [t for t, m in stamps if m.startswith("transforming")]
    if not build or not fft:
        return out
    spec_end = fft[-1]
    spec_start = spec_end - spectra_s
    out.update(basis_s=spec_start - t_start, fill_s=build[-1] - spec_start, fft_s=spec_end - build[-1],
               rest_s=t_end - spec_end)
    return out


def run_volume(volume: Volume, *, basis: str = "svd", n_spectra: int = 9, image_size: int = 256,
               repeats: int = 7, tf_repeats: int = 40, preprocess_repeats: int = 1, seed: int = 0,
               scipy: bool = True, vtk: bool = True, warm_up: bool = True) -> dict:
    """All measurements for one volume (call it in a fresh process for a meaningful peak RSS)."""
    res: dict = {"name": volume.name, "shape": list(volume.shape), "dtype": str(volume.data.dtype),
                 "spacing": list(volume.spacing), "basis": basis, "n_spectra": n_spectra,
                 "image_size": image_size, "repeats": repeats, "tf_repeats": tf_repeats,
                 "load_before": load_average()}
    cpu0 = cpu_snapshot()
    if warm_up:
        warm_up_kernels(basis, n_spectra, volume.data)
    gc.collect()
    mem0 = memory_status()
    stamps: list[tuple[float, str]] = []
    t0 = time.perf_counter()
    renderer = FourierRenderer(volume, basis=basis, n_spectra=n_spectra, image_size=image_size,
                               progress=lambda f, msg: stamps.append((time.perf_counter(), str(msg))))
    wall = time.perf_counter() - t0
    mem1 = memory_status()
    res["preprocess_phases"] = preprocess_phases(stamps, t0, t0 + wall, renderer.preprocess_seconds)
    times, spectra_times = [wall], [renderer.preprocess_seconds]
    for _ in range(max(0, preprocess_repeats - 1)):
        del renderer
        gc.collect()
        t0 = time.perf_counter()
        renderer = FourierRenderer(volume, basis=basis, n_spectra=n_spectra, image_size=image_size)
        times.append(time.perf_counter() - t0)
        spectra_times.append(renderer.preprocess_seconds)
    res.update(preprocess_s=median(times), preprocess_all_s=times, spectra_s=median(spectra_times),
               rss_before_gib=mem0["VmRSS"], peak_rss_gib=mem1["VmHWM"], spectra_gib=renderer.nbytes / 2**30,
               padded_shape=list(renderer.padded_shape), floor=renderer.floor,
               value_range=list(renderer.value_range), field_of_view_mm=renderer.field_of_view,
               basis_terms=renderer.basis.n_spectra)

    tau_ref = reference_threshold(renderer.value_range)
    tf_ref = TransferFunction.threshold(tau_ref)
    taus = threshold_values(renderer.value_range, tf_repeats, seed + 1)
    rot_preview = random_rotations(repeats, seed + 2)
    rot_final = random_rotations(repeats, seed + 3)
    res["tau_ref"] = tau_ref

    walls, parts, frames = bench_fvr_views(renderer, rot_preview, tf_ref, "preview", image_size)
    res.update(fvr_view_preview_ms=median(walls), fvr_view_preview_p90_ms=p90(walls),
               fvr_view_preview_all_ms=walls, fvr_preview_parts=parts,
               preview_shape=list(frames[0].geometry.shape))
    walls, parts, final_frames = bench_fvr_views(renderer, rot_final, tf_ref, "final", image_size)
    res.update(fvr_view_final_ms=median(walls), fvr_view_final_p90_ms=p90(walls), fvr_view_final_all_ms=walls,
               fvr_final_parts=parts,
               final_shape=list(final_frames[0].geometry.shape),
               pixel_size_mm=final_frames[0].geometry.pixel_size)
    res["fvr_error_estimate"] = median(renderer.error_estimate(r, tf_ref)["image_relative_error"] for r in rot_final)
    walls, tf_frames = bench_fvr_tf(renderer, rot_final[-1], taus, image_size)
    res.update(fvr_tf_ms=median(walls), fvr_tf_p90_ms=p90(walls), fvr_tf_all_ms=walls,
               fvr_tf_weight_ms=median(f.timings.get("weight_ms", np.nan) for f in tf_frames))
    # the frames whose thresholds put exact edges to work (voxels splatted) against those the basis serves alone
    banded = [f.timings.get("band_voxels", 0) > 0 for f in tf_frames]
    res.update(fvr_tf_plain_ms=median(w for w, b in zip(walls, banded) if not b),
               fvr_tf_bands_ms=median(w for w, b in zip(walls, banded) if b),
               fvr_tf_band_frames=int(sum(banded)), fvr_tf_frames=len(banded))

    if scipy:
        # the renderer's last view is rot_final[-1] (the TF-change view); scipy ends on the same view
        res.update(bench_scipy(volume, renderer.floor, final_frames, tf_ref, taus, tf_frames))
    del tf_frames, frames
    if vtk:
        try:
            res.update(bench_vtk(volume, image_size, renderer.field_of_view, renderer.floor, rot_final,
                                 tau_ref, taus[: max(5, tf_repeats // 2)], final_frames[-1].image))
        except Exception as exc:  # report, do not lose the other numbers
            res["vtk_error"] = f"{type(exc).__name__}: {exc}"
    res["load_after"] = load_average()
    res["others_cores"] = others_cores(cpu0)
    add_ratios(res)
    return res


def add_ratios(res: dict) -> None:
    def ratio(a: str, b: str) -> float:
        x, y = res.get(a), res.get(b)
        return float(x) / float(y) if x is not None and y and np.isfinite(x) else float("nan")

    res["ratio_scipy_view"] = ratio("scipy_view_ms", "fvr_view_final_ms")
    res["ratio_scipy_tf"] = ratio("scipy_tf_ms", "fvr_tf_ms")
    res["ratio_scipy_tf_plain"] = ratio("scipy_tf_ms", "fvr_tf_plain_ms")
    res["ratio_scipy_tf_bands"] = ratio("scipy_tf_ms", "fvr_tf_bands_ms")
    res["ratio_vtk_view"] = ratio("vtk_view_ms", "fvr_view_preview_ms")
    res["ratio_vtk_view_final"] = ratio("vtk_view_ms", "fvr_view_final_ms")
    res["ratio_vtk_tf"] = ratio("vtk_tf_ms", "fvr_tf_ms")


# ------------------------------------------------------------------------------------------------ report
def _check(value, op: str, limit: float) -> str:
    if value is None or not np.isfinite(value):
        return "n/a"
    ok = {"<=": value <= limit, ">=": value >= limit, ">": value > limit}[op]
    return "PASS" if ok else "FAIL"


def _fmt(v, nd: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    if not np.isfinite(v):
        return "-"
    if abs(v) >= 1000:
        return f"{v:.0f}"
    if abs(v) >= 100:
        return f"{v:.0f}" if nd <= 1 else f"{v:.{nd - 1}f}"
    return f"{v:.{nd}f}"


def _parts(p: dict | None) -> str:
    if not p:
        return "-"
    return "/".join(_fmt(p.get(k), 1) for k in ("points_ms", "slice_ms", "fft_ms", "weight_ms"))


def format_table(results: dict[str, dict], meta: dict) -> str:
    names = list(results)
    w0 = 40
    part_cells = [_parts(results[n].get(k)) for n in names for k in ("fvr_preview_parts", "fvr_final_parts")]
    wv = max(13, *(len(n) + 2 for n in names), *(len(c) + 2 for c in part_cells))

    def row(label: str, cells: list[str], target: str = "", verdict: str = "", others: str = "") -> str:
        return (f"{label:<{w0}}" + "".join(f"{c:>{wv}}" for c in cells)
                + (f"  {target:<22}{verdict:<8}{others}" if target else ""))

    lines = []
    preview = "x".join(map(str, next(iter(results.values())).get("preview_shape", ["?"])))
    lines.append(f"FVR engine benchmark: basis {meta['basis']}, {meta['n_spectra']} complex spectra, final image "
                 f"{meta['image_size']}x{meta['image_size']} (preview {preview}); "
                 f"medians of {meta['repeats']} views / {meta['tf_repeats']} thresholds")
    lines.append(f"host: {meta['host']}; VTK offscreen: {meta.get('vtk', 'not run')}")
    lines.append("")
    lines.append(row("", names, "target", "result", "other volumes"))
    lines.append("-" * (w0 + wv * len(names) + 50))

    def g(key):
        return [results[n].get(key) for n in names]

    target_map = {t[0]: t for t in TARGETS}

    def metric(label: str, key: str, nd: int = 1, values=None) -> None:
        vals = g(key) if values is None else values
        cells = [_fmt(v, nd) for v in vals]
        if key in target_map:
            _, op, limit, unit, where, _ = target_map[key]
            tgt = f"{op} {limit:g} {unit} @{where}"
            verdict = _check(results[where].get(key), op, limit) if where in results else "n/a"
            others = ", ".join(f"{n} {_check(results[n].get(key), op, limit)}" for n in names if n != where)
            lines.append(row(label, cells, tgt, verdict, others))
        else:
            lines.append(row(label, cells))

    def cells(fn) -> list[str]:
        return [fn(results[n]) for n in names]

    phase_keys = ("basis_s", "fill_s", "fft_s", "rest_s")
    lines.append(row("volume shape", cells(lambda r: "x".join(map(str, r["shape"])))))
    metric("spectra size (GiB)", "spectra_gib", 2)
    metric("preprocess, constructor wall (s)", "preprocess_s", 2)
    metric("  of which spectra (preprocess_seconds)", "spectra_s", 2)
    lines.append(row("  basis/alloc+fill/fft/rest (s)", cells(
        lambda r: "/".join(_fmt(r.get("preprocess_phases", {}).get(k), 1) for k in phase_keys))))
    metric("peak RSS after preprocessing (GiB)", "peak_rss_gib", 2)
    metric("  RSS before preprocessing (GiB)", "rss_before_gib", 2)
    metric("FVR new view, preview (ms)", "fvr_view_preview_ms")
    lines.append(row("  points/slice/fft/weight (ms)", cells(lambda r: _parts(r.get("fvr_preview_parts")))))
    metric("FVR new view, final (ms)", "fvr_view_final_ms")
    lines.append(row("  points/slice/fft/weight (ms)", cells(lambda r: _parts(r.get("fvr_final_parts")))))
    metric("FVR TF change, final (ms)", "fvr_tf_ms", 2)
    metric("  p90 (ms)", "fvr_tf_p90_ms", 2)
    lines.append(row("  basis alone / with exact edges (ms)", cells(
        lambda r: f"{_fmt(r.get('fvr_tf_plain_ms'), 2)} / {_fmt(r.get('fvr_tf_bands_ms'), 2)}")))
    lines.append(row("  frames with exact edges", cells(
        lambda r: f"{r.get('fvr_tf_band_frames', '-')} of {r.get('fvr_tf_frames', '-')}")))
    metric("scipy new view (ms)", "scipy_view_ms")
    metric("scipy TF change (ms)", "scipy_tf_ms")
    metric("VTK new view (ms)", "vtk_view_ms")
    metric("VTK TF change (ms)", "vtk_tf_ms")
    metric("VTK first render / setup (s)", "vtk_setup_s", 2)
    metric("scipy/FVR new view (final)", "ratio_scipy_view")
    metric("scipy/FVR TF change", "ratio_scipy_tf")
    lines.append(row("  basis alone / with exact edges", cells(
        lambda r: f"{_fmt(r.get('ratio_scipy_tf_plain'), 0)} / {_fmt(r.get('ratio_scipy_tf_bands'), 0)}")))
    metric("VTK/FVR new view (FVR preview)", "ratio_vtk_view", 2)
    metric("VTK/FVR new view (FVR final)", "ratio_vtk_view_final", 2)
    metric("VTK/FVR TF change", "ratio_vtk_tf")
    metric("FVR vs scipy rel L2 (median of views)", "agree_view_rel_l2", 3)
    metric("FVR vs scipy pre-classified rel L2", "agree_preclassified_rel_l2", 3)
    metric("FVR own error estimate (median)", "fvr_error_estimate", 3)
    metric("VTK vs FVR image correlation", "vtk_fvr_correlation", 3)
    lines.append(row("tau / pixel mm / scipy steps per ray", cells(
        lambda r: f"{_fmt(r.get('tau_ref'), 0)}/{_fmt(r.get('pixel_size_mm'), 2)}/{r.get('scipy_steps', '-')}")))
    metric("CPU used by other processes (cores)", "others_cores", 2)
    busy = [results[n].get("others_cores") for n in names]
    busy = [b for b in busy if b is not None and np.isfinite(b)]
    if busy and max(busy) > 0.25:
        lines.append(f"WARNING: other processes used up to {max(busy):.2f} of {os.cpu_count()} cores on average "
                     "during a volume's run: timings are inflated; rerun on an idle machine")
    for n in names:
        if "vtk_error" in results[n]:
            lines.append(f"VTK failed on {n}: {results[n]['vtk_error']}")
    return "\n".join(lines)


def host_text() -> str:
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError, AttributeError):
        total = float("nan")
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} cores ({cpu}), {total:.0f} GiB"


# -------------------------------------------------------------------------------------------------- main
def _worker(args: argparse.Namespace) -> int:
    volume, how = load_volume(args.worker, args.data_dir)
    res = run_volume(volume, basis=args.basis, n_spectra=args.n_spectra, image_size=args.image_size,
                     repeats=args.repeats, tf_repeats=args.tf_repeats,
                     preprocess_repeats=args.preprocess_repeats, seed=args.seed,
                     scipy=not args.no_scipy, vtk=not args.no_vtk)
    res["loader"] = how
    Path(args.json).write_text(json.dumps(res, default=float))
    return 0


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--volumes", nargs="+", default=list(DEFAULT_VOLUMES), choices=list(VOLUMES),
                   help="volumes to run, each in its own subprocess (default: engine bonsai head)")
    p.add_argument("--repeats", type=int, default=7, help="distinct random rotations per new-view median (7)")
    p.add_argument("--tf-repeats", type=int, default=40, help="thresholds per TF-change median (40)")
    p.add_argument("--preprocess-repeats", type=int, default=1, help="preprocessing runs per volume (1)")
    p.add_argument("--image-size", type=int, default=256, help="final image size in pixels (256)")
    p.add_argument("--basis", choices=["svd", "fourier"], default="svd")
    p.add_argument("--n-spectra", type=int, default=9, help="complex spectra M (9; fourier: t = M - 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--data-dir", type=Path, default=None, help=f"shared data folder (default {DATA_DIR})")
    p.add_argument("--no-scipy", action="store_true", help="skip the scipy baseline")
    p.add_argument("--no-vtk", action="store_true", help="skip the VTK baseline")
    p.add_argument("--json-out", type=Path, default=None, help="also write all results to this JSON file")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    p.add_argument("--json", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.repeats < 1 or args.tf_repeats < 1 or args.preprocess_repeats < 1:
        p.error("repeats must be >= 1")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.worker:
        return _worker(args)
    results: dict[str, dict] = {}
    forwarded = ["--repeats", str(args.repeats), "--tf-repeats", str(args.tf_repeats),
                 "--preprocess-repeats", str(args.preprocess_repeats), "--image-size", str(args.image_size),
                 "--basis", args.basis, "--n-spectra", str(args.n_spectra), "--seed", str(args.seed)]
    if args.data_dir:
        forwarded += ["--data-dir", str(args.data_dir)]
    if args.no_scipy:
        forwarded.append("--no-scipy")
    if args.no_vtk:
        forwarded.append("--no-vtk")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.volumes:
            out = Path(tmp) / f"{name}.json"
            print(f"[bench] {name}: running in a fresh process ...", file=sys.stderr, flush=True)
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", name,
                                   "--json", str(out), *forwarded], cwd=str(ROOT))
            if proc.returncode != 0 or not out.exists():
                print(f"[bench] {name}: worker failed (exit {proc.returncode})", file=sys.stderr)
                continue
            results[name] = json.loads(out.read_text())
            print(f"[bench] {name}: done in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    if not results:
        print("no volume finished", file=sys.stderr)
        return 1
    vtk_runs = [r for r in results.values() if "vtk_window" in r]
    meta = {"basis": args.basis, "n_spectra": args.n_spectra, "image_size": args.image_size,
            "repeats": args.repeats, "tf_repeats": args.tf_repeats, "host": host_text()}
    if vtk_runs:
        r = vtk_runs[0]
        disp = f"DISPLAY={r['vtk_display']}" if r.get("vtk_display") else "no X display, pyvista off_screen=True"
        meta["vtk"] = f"{r['vtk_window']} ({disp}), {r['vtk_threads']} ray-cast threads"
    print(format_table(results, meta))
    if args.json_out:
        args.json_out.write_text(json.dumps({"meta": meta, "results": results}, indent=1, default=float))
    return 0 if len(results) == len(args.volumes) else 1


if __name__ == "__main__":
    sys.exit(main())
