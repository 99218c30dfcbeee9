#!/usr/bin/env python
"""Performance benchmark of the FVR engine against a spatial-domain (scipy) and a VTK CPU ray-cast renderer.

    python benchmarks/bench_engine.py [--volumes bonsai head ct600] [--repeats N] [--image-size N]

Each volume runs in a fresh subprocess (so its peak RSS is that volume's own), which loads the volume,
builds the FourierRenderer with an empty disk cache (the first open; timed, VmHWM read right after), then
reopens it from the cache in another fresh process (imports, load and the first image, timed), then times,
at the same final image size (256 for the 256^3 volumes, 512 for the CTs unless ``--image-size``): FVR new
views of a transfer function not yet refined (the M spectra) and of a refined one (its exact spectrum, what
the viewer shows once a threshold rests), transfer-function changes at a fixed view, the scipy baseline on
the same image grids (Frame.geometry), and VTK's vtkFixedPointVolumeRayCastMapper (additive blend,
offscreen). ``ct600`` is made from the head (mirrored copies stacked along z to 702 slices, written to a
temporary NRRD and read back): a clinical-length CT. The parent prints one table with the medians, the
speed ratios and PASS/FAIL against the targets. See benchmarks/README.md for the rows.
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
from fvr_core.classes import ClassView, ColourClass  # noqa: E402
from fvr_core.depth import depth_cued_frame  # noqa: E402
from fvr_core.io import load_volume as project_loader  # noqa: E402
from fvr_core.views import quaternion_to_matrix  # noqa: E402

DATA_DIR = Path(os.environ.get("FVR_DATA_DIR", ROOT.parent / "shared" / "data"))

#: name -> (path under DATA_DIR, value units, short description)
VOLUMES: dict[str, tuple[str | None, str, str]] = {
    "engine": ("open_scivis/engine.nii.gz", "", "GE engine CT, 256x256x128 uint8"),
    "bonsai": ("open_scivis/bonsai.nii.gz", "", "bonsai CT, 256^3 uint8"),
    "head": ("visible_human_female_head_512x512x234_HU.nrrd", "HU", "Visible Human female head CT, 512x512x234 HU"),
    "ct600": (
        "visible_human_female_head_512x512x234_HU.nrrd",
        "HU",
        "clinical-length CT made from the head: 512x512x702 HU (3 mirrored copies along z)",
    ),
    "synthetic": (None, "", "synthetic 40x36x30 blobs, anisotropic spacing (smoke test)"),
}
DEFAULT_VOLUMES = ("bonsai", "head", "ct600")
#: the final image size per volume when --image-size is not given
IMAGE_SIZES = {"head": 512, "ct600": 512}

#: (result key, comparison, limit, unit, volume it applies to, description): issue 13's table
TARGETS = [
    ("peak_rss_gib", "<=", 5.0, "GiB", "head", "peak memory"),
    ("peak_rss_gib", "<=", 12.0, "GiB", "ct600", "peak memory"),
    ("preprocess_s", "<=", 15.0, "s", "head", "preprocessing (first open)"),
    ("reopen_s", "<=", 3.0, "s", "head", "reopen to first image (cache)"),
    ("fvr_view_final_exact_ms", "<=", 60.0, "ms", "head", "new view, final (refined)"),
    ("ratio_vtk_view_final_exact", ">=", 3.0, "x", "head", "vs VTK, new view final"),
    ("fvr_tf_ms", "<=", 1.0, "ms", "head", "TF change"),
    ("preprocess_s", "<=", 4.0, "s", "bonsai", "preprocessing"),
    ("fvr_view_final_exact_ms", "<=", 15.0, "ms", "bonsai", "new view, final (refined)"),
    ("fvr_tf_ms", "<=", 0.3, "ms", "bonsai", "TF change"),
    # issue 19: colour classes and depth cueing
    ("fvr_class_change_ms", "<=", 1.0, "ms", "bonsai", "one of four classes changed"),
    ("ratio_depth_view", "<=", 1.6, "x", "bonsai", "depth-cued / plain new view"),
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
    return Volume(
        np.clip(np.round(data), 0, None).astype(np.int16),
        spacing=(1.0, 1.2, 0.9),
        origin=(-20.0, 5.0, 30.0),
        name="synthetic",
    )


def write_nrrd(path: Path, data: np.ndarray, like: Volume) -> Path:
    """``data`` as a raw NRRD with ``like``'s spacing and origin (LPS, axis-aligned), index order i, j, k."""
    import nrrd

    header = {
        "space": "left-posterior-superior",
        "space directions": np.diag(like.spacing).tolist(),
        "space origin": list(like.origin),
        "encoding": "raw",
        "kinds": ["domain"] * 3,
    }
    nrrd.write(str(path), np.asfortranarray(data), header, index_order="F")
    return path


def clinical_length_ct(head: Volume, folder: Path, slices: int = 600) -> Path:
    """A NRRD of at least ``slices`` slices made from the head: copies stacked along z, every other one
    mirrored (so anatomy meets anatomy at the seams), 1 mm; written raw to ``folder`` (nothing is kept)."""
    data = np.asarray(head.data)
    copies, k = [], 0
    while sum(c.shape[2] for c in copies) < slices:
        copies.append(data if k % 2 == 0 else data[:, :, ::-1])
        k += 1
    stacked = np.concatenate(copies, axis=2)
    return write_nrrd(folder / f"ct_{stacked.shape[0]}x{stacked.shape[1]}x{stacked.shape[2]}_HU.nrrd", stacked, head)


def load_volume(name: str, data_dir: Path | None = None, scratch: Path | None = None) -> tuple[Volume, str]:
    """(Volume, loader used) for a benchmark volume name; ``synthetic`` needs no data; ``ct600`` is written to
    ``scratch`` (a temporary folder) from the head and read back from there."""
    if name not in VOLUMES:
        raise SystemExit(f"unknown volume {name!r}; choose from {', '.join(VOLUMES)}")
    rel, units, _ = VOLUMES[name]
    if rel is None and scratch is None:
        return synthetic_volume(), "synthetic"
    if rel is None:  # written and read back, so that the reopen reads the very same file
        vol = synthetic_volume()
        path = write_nrrd(scratch / "synthetic.nrrd", vol.data, vol)
        return project_loader(path), f"fvr_core.io.load_volume ({path.name})"
    if name == "ct600":
        head, _ = load_volume("head", data_dir)
        made = clinical_length_ct(head, scratch or Path(tempfile.mkdtemp()))
        del head
        vol = project_loader(made)
        return (vol if vol.units else vol.replace(units="HU")), f"fvr_core.io.load_volume ({made.name})"
    path = Path(data_dir or DATA_DIR) / rel
    if not path.exists():
        raise SystemExit(f"{path} not found: set FVR_DATA_DIR to the shared data folder")
    vol, how = project_loader(path), "fvr_core.io.load_volume"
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
def bench_fvr_views(
    renderer: FourierRenderer, rotations: list[np.ndarray], transfer: TransferFunction, quality: str, image_size: int
) -> tuple[list[float], dict, list]:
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


def bench_fvr_tf(
    renderer: FourierRenderer, rotation: np.ndarray, taus: list[float], image_size: int, keep: int = 10
) -> tuple[list[float], list]:
    """Wall ms of each transfer-function change on an already sliced view, and the first ``keep`` frames.

    Like the viewer, which shows a frame and drops the one before, the loop lets each frame go once the next
    is rendered; what it keeps for the scipy comparison is a copy made outside the timing. (Holding on to
    the frames themselves would make every frame's image fresh memory from the kernel: 64 page faults,
    +75 us on a 256^2 image, about a third of a threshold change.) Only ``keep`` copies are kept: 40 of them
    at 512^2 would add 40 MB of the benchmark's own to the peak memory it reports.
    """
    walls, frames = [], []
    renderer.render(rotation, TransferFunction.threshold(taus[0]), quality="final", image_size=image_size)
    for tau in taus:
        tf = TransferFunction.threshold(tau)
        t0 = time.perf_counter()
        frame = renderer.render(rotation, tf, quality="final", image_size=image_size)
        walls.append(_ms(t0))
        assert not frame.resliced, "the same rotation must not reslice"
        if len(frames) < keep:
            frames.append(dataclasses.replace(frame, image=frame.image.copy()))
        else:  # only what the band statistics below need
            frames.append(dataclasses.replace(frame, image=np.zeros((1, 1), np.float32)))
        del frame
    return walls, frames


def spread(xs) -> str:
    """min..max of a list of timings, for the table."""
    xs = [x for x in xs if np.isfinite(x)]
    return f"{min(xs):.2f}..{max(xs):.2f}" if xs else "-"


def bench_classes(
    renderer: FourierRenderer, rotation: np.ndarray, value_range: tuple[float, float], image_size: int, n: int
) -> dict:
    """Wall ms of changing one of four colour classes at a fixed view (``ClassView.set_class``: its weighted
    sum and the RGB update; then again with exact edges), ``n`` changes, the moved class cycling through the
    four."""
    lo, hi = value_range
    edges = [lo + f * (hi - lo) for f in (0.1, 0.3, 0.5, 0.7, 1.0)]
    colours = [(0.2, 0.9, 1.0), (0.95, 0.7, 0.55), (1.0, 0.15, 0.1), (1.0, 0.95, 0.8)]
    classes = [
        ColourClass(TransferFunction.window(edges[i], edges[i + 1]), colours[i], 1.0, f"class {i}") for i in range(4)
    ]
    out: dict = {}
    for exact_edges, key in ((False, "fvr_class_change"), (True, "fvr_class_change_edges")):
        cv = ClassView(renderer, rotation, classes, "final", image_size, exact_edges=exact_edges)
        rng = np.random.default_rng(19)
        walls = []
        for k in range(n):
            i = k % 4
            a, b = edges[i], edges[i + 1]
            jitter = 0.05 * (hi - lo) * rng.uniform(-1, 1, 2)
            new = ColourClass(TransferFunction.window(a + jitter[0], max(a + jitter[0], b + jitter[1])), colours[i])
            t0 = time.perf_counter()
            cv.set_class(i, new)
            walls.append(_ms(t0))
        out.update({f"{key}_ms": median(walls), f"{key}_p90_ms": p90(walls), f"{key}_spread": spread(walls)})
    out["fvr_class_changes"] = n
    return out


def bench_depth(
    renderer: FourierRenderer, rotations: list[np.ndarray], transfer: TransferFunction, image_size: int, tag: str
) -> dict:
    """New views with depth cueing against plain new views, interleaved in the same run (distinct rotations,
    so each reslices): wall ms of each, and the ratio of the medians with its spread over pairs."""
    renderer.render(random_rotations(1, 54321)[0], transfer, image_size=image_size)  # plans
    depth_cued_frame(renderer, random_rotations(1, 54322)[0], transfer, 0.7, image_size=image_size)
    plain, cued = [], []
    for k, r in enumerate(rotations):
        other = r @ quaternion_to_matrix(np.array([np.cos(0.1), np.sin(0.1), 0.0, 0.0]))  # another view
        for which in (0, 1) if k % 2 == 0 else (1, 0):  # alternate which goes first
            t0 = time.perf_counter()
            if which == 0:
                frame = renderer.render(r, transfer, image_size=image_size)
                plain.append(_ms(t0))
                assert frame.resliced
            else:
                depth_cued_frame(renderer, other, transfer, 0.7, image_size=image_size)
                cued.append(_ms(t0))
    ratios = [c / p for c, p in zip(cued, plain)]
    return {
        f"fvr_view_{tag}_ms": median(plain),
        f"fvr_depth_view_{tag}_ms": median(cued),
        f"fvr_depth_view_{tag}_spread": spread(cued),
        f"fvr_view_{tag}_spread": spread(plain),
        f"ratio_depth_view{'' if tag == 'basis' else '_' + tag}": median(cued) / median(plain),
        f"ratio_depth_view_{tag}_pairs": spread(ratios),
    }


def bench_scipy(
    volume: Volume, floor: float, final_frames: list, transfer: TransferFunction, taus: list[float], tf_frames: list
) -> dict:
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
        for tau, frame in [(t, f) for t, f in zip(taus, tf_frames) if f.image.shape == final_frames[0].image.shape]:
            t0 = time.perf_counter()
            img = sp.classify_sum(TransferFunction.threshold(tau))
            walls.append(_ms(t0))
            errs.append(relative_l2(frame.image, img))
        res["scipy_tf_ms"] = median(walls)
        res["agree_tf_rel_l2"] = median(errs)
    return res


def bench_vtk(
    volume: Volume,
    image_size: int,
    fov: float,
    floor: float,
    rotations: list[np.ndarray],
    tau_ref: float,
    taus: list[float],
    fvr_last_image: np.ndarray | None = None,
) -> dict:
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


#: preprocessing phases as the constructor reports them (message prefix -> short column name)
PHASES = (
    ("analysing values", "scan"),
    ("grouping voxels", "group"),
    ("fitting the value basis", "basis"),
    ("allocating memory", "alloc"),
    ("transforming", "fft"),
    ("preparing the error", "rest"),
    ("planning image", "rest"),
    ("ready", "rest"),
)


def preprocess_phases(stamps: list[tuple[float, str]], t_start: float, t_end: float) -> dict:
    """Seconds per preprocessing phase from the constructor's progress messages (each message's time runs
    until the next message of another phase)."""
    out = {f"{name}_s": 0.0 for _, name in PHASES}
    marks = []
    for t, msg in stamps:
        name = next((n for prefix, n in PHASES if msg.startswith(prefix)), "rest")
        if not marks or marks[-1][1] != name:
            marks.append((t, name))
    for (t, name), nxt in zip(marks, [m[0] for m in marks[1:]] + [t_end]):
        out[f"{name}_s"] += nxt - t
    if marks:
        out["scan_s"] += marks[0][0] - t_start
    return out


#: the second open, in a fresh interpreter: imports, load, renderer from the cache, the first final image
REOPEN_SCRIPT = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
from fvr_core import FourierRenderer, TransferFunction
from fvr_core.cache import SpectraCache
from fvr_core.io import load_volume
t1 = time.perf_counter()
path, cache_dir, size, tau = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
vol = load_volume(path)
t2 = time.perf_counter()
r = FourierRenderer(vol, image_size=size, cache=SpectraCache(cache_dir))
t3 = time.perf_counter()
frame = r.render(np.eye(3), TransferFunction.threshold(tau), quality="final")
t4 = time.perf_counter()
print(json.dumps({"imports_s": t1 - t0, "load_s": t2 - t1, "renderer_s": t3 - t2, "first_image_s": t4 - t3,
                  "in_process_s": t4 - t0, "from_cache": r.from_cache, "image_sum": float(frame.image.sum())}))
"""


def bench_reopen(path: Path, cache_dir: Path, image_size: int, tau: float) -> dict:
    """Open ``path`` again in a fresh process with the cache filled by the first open (its file is still in
    the page cache, as after a recent first open); the wall time includes the interpreter's start."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", REOPEN_SCRIPT, str(path), str(cache_dir), str(image_size), repr(tau)],
        cwd=str(ROOT),
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"reopen_error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "failed"}
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"reopen_s": wall, "reopen_parts": got, "reopen_from_cache": bool(got["from_cache"])}


def run_volume(
    volume: Volume,
    *,
    basis: str = "svd",
    n_spectra: int = 9,
    image_size: int = 256,
    repeats: int = 7,
    tf_repeats: int = 40,
    preprocess_repeats: int = 1,
    seed: int = 0,
    scipy: bool = True,
    vtk: bool = True,
    warm_up: bool = True,
    source: Path | None = None,
    scratch: Path | None = None,
) -> dict:
    """All measurements for one volume (call it in a fresh process for a meaningful peak RSS).

    With ``source`` (the file the volume was read from) and ``scratch`` (a temporary folder), the first open
    fills a disk cache in ``scratch`` and a fresh process then reopens ``source`` from it.
    """
    from fvr_core.cache import SpectraCache

    res: dict = {
        "name": volume.name,
        "shape": list(volume.shape),
        "dtype": str(volume.data.dtype),
        "spacing": list(volume.spacing),
        "basis": basis,
        "n_spectra": n_spectra,
        "image_size": image_size,
        "repeats": repeats,
        "tf_repeats": tf_repeats,
        "load_before": load_average(),
    }
    cpu0 = cpu_snapshot()
    if warm_up:
        warm_up_kernels(basis, n_spectra, volume.data)
    gc.collect()
    mem0 = memory_status()
    cache_dir = Path(scratch) / "cache" if scratch is not None else None
    cache = SpectraCache(cache_dir) if cache_dir is not None else None
    stamps: list[tuple[float, str]] = []
    t0 = time.perf_counter()
    renderer = FourierRenderer(
        volume,
        basis=basis,
        n_spectra=n_spectra,
        image_size=image_size,
        cache=cache,
        progress=lambda f, msg: stamps.append((time.perf_counter(), str(msg))),
    )
    wall = time.perf_counter() - t0
    mem1 = memory_status()
    res["preprocess_phases"] = preprocess_phases(stamps, t0, t0 + wall)
    if cache is not None:
        t0 = time.perf_counter()
        # the entry is written in the background from the spectra: the reopen needs it whole, and a repeated
        # build must neither share the cores with the write nor hold both sets of spectra (the peak RSS)
        cache.wait()
        res["cache_write_wait_s"] = time.perf_counter() - t0
    times = [wall]
    for _ in range(max(0, preprocess_repeats - 1)):
        del renderer
        gc.collect()
        t0 = time.perf_counter()
        renderer = FourierRenderer(volume, basis=basis, n_spectra=n_spectra, image_size=image_size)
        times.append(time.perf_counter() - t0)
    res.update(
        preprocess_s=median(times),
        preprocess_all_s=times,
        peak_rss_build_gib=mem1["VmHWM"],
        rss_before_gib=mem0["VmRSS"],
        spectra_gib=renderer.spectra.nbytes / 2**30,
        held_gib=renderer.nbytes / 2**30,
        padded_shape=list(renderer.padded_shape),
        box_shape=list(renderer.box_shape),
        storage=renderer.storage,
        band_limit=renderer.band_limit,
        floor=renderer.floor,
        value_range=list(renderer.value_range),
        field_of_view_mm=renderer.field_of_view,
        basis_terms=renderer.basis.n_spectra,
    )

    tau_ref = reference_threshold(renderer.value_range)
    if volume.units == "HU":
        tau_ref = 300.0  # bone, where the issue's figures are taken
    tf_ref = TransferFunction.threshold(tau_ref)
    taus = threshold_values(renderer.value_range, tf_repeats, seed + 1)
    rot_preview = random_rotations(repeats, seed + 2)
    rot_final = random_rotations(repeats, seed + 3)
    res["tau_ref"] = tau_ref

    walls, parts, frames = bench_fvr_views(renderer, rot_preview, tf_ref, "preview", image_size)
    res.update(
        fvr_view_preview_ms=median(walls),
        fvr_view_preview_p90_ms=p90(walls),
        fvr_view_preview_all_ms=walls,
        fvr_preview_parts=parts,
        preview_shape=list(frames[0].geometry.shape),
    )
    walls, parts, final_frames = bench_fvr_views(renderer, rot_final, tf_ref, "final", image_size)
    res.update(
        fvr_view_final_ms=median(walls),
        fvr_view_final_p90_ms=p90(walls),
        fvr_view_final_all_ms=walls,
        fvr_final_parts=parts,
        final_shape=list(final_frames[0].geometry.shape),
        pixel_size_mm=final_frames[0].geometry.pixel_size,
    )
    res["fvr_error_estimate"] = median(renderer.error_estimate(r, tf_ref)["image_relative_error"] for r in rot_final)
    walls, tf_frames = bench_fvr_tf(renderer, rot_final[-1], taus, image_size)
    res.update(
        fvr_tf_ms=median(walls),
        fvr_tf_p90_ms=p90(walls),
        fvr_tf_all_ms=walls,
        fvr_tf_weight_ms=median(f.timings.get("weight_ms", np.nan) for f in tf_frames),
    )
    # the frames whose thresholds put exact edges to work (voxels splatted) against those the basis serves alone
    banded = [f.timings.get("band_voxels", 0) > 0 for f in tf_frames]
    res.update(
        fvr_tf_plain_ms=median(w for w, b in zip(walls, banded) if not b),
        fvr_tf_bands_ms=median(w for w, b in zip(walls, banded) if b),
        fvr_tf_band_frames=int(sum(banded)),
        fvr_tf_frames=len(banded),
    )
    res.update(bench_classes(renderer, rot_final[-1], renderer.value_range, image_size, tf_repeats))
    res.update(bench_depth(renderer, random_rotations(repeats, seed + 4), tf_ref, image_size, "basis"))
    # the settled image: the resting threshold refined (its own exact spectrum), then new views of it
    t0 = time.perf_counter()
    renderer.refine(tf_ref)
    res["refine_s"] = time.perf_counter() - t0
    res.update(bench_depth(renderer, random_rotations(repeats, seed + 5), tf_ref, image_size, "refined"))
    walls, parts, exact_frames = bench_fvr_views(renderer, rot_final, tf_ref, "final", image_size)
    res.update(
        fvr_view_final_exact_ms=median(walls),
        fvr_view_final_exact_p90_ms=p90(walls),
        fvr_view_final_exact_all_ms=walls,
        fvr_final_exact_parts=parts,
        exact_vs_basis_rel_l2=median(relative_l2(e.image, f.image) for e, f in zip(exact_frames, final_frames)),
    )
    res["peak_rss_gib"] = memory_status()["VmHWM"]  # the FVR phase: build, views, TF changes, refinement
    floor = renderer.floor
    del renderer, frames
    gc.collect()
    if source is not None and cache_dir is not None:
        res.update(bench_reopen(source, cache_dir, image_size, tau_ref))

    if scipy:
        # the renderer's last M-path view is rot_final[-1] (the TF-change view); scipy ends on the same view
        res.update(bench_scipy(volume, floor, exact_frames, tf_ref, taus, tf_frames))
    del tf_frames
    if vtk:
        try:
            res.update(
                bench_vtk(
                    volume,
                    image_size,
                    res["field_of_view_mm"],
                    floor,
                    rot_final,
                    tau_ref,
                    taus[: max(5, tf_repeats // 2)],
                    exact_frames[-1].image,
                )
            )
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
    res["ratio_vtk_view_final_exact"] = ratio("vtk_view_ms", "fvr_view_final_exact_ms")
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
        return (
            f"{label:<{w0}}"
            + "".join(f"{c:>{wv}}" for c in cells)
            + (f"  {target:<24}{verdict:<8}{others}" if target else "")
        )

    lines = []
    preview = "x".join(map(str, next(iter(results.values())).get("preview_shape", ["?"])))
    sizes = ", ".join(f"{n} {results[n].get('image_size')}" for n in names)
    lines.append(
        f"FVR engine benchmark: basis {meta['basis']}, {meta['n_spectra']} complex spectra, final image "
        f"({sizes}) (preview of the first {preview}); "
        f"medians of {meta['repeats']} views / {meta['tf_repeats']} thresholds"
    )
    lines.append(f"host: {meta['host']}; VTK offscreen: {meta.get('vtk', 'not run')}")
    lines.append("")
    lines.append(row("", names, "target", "result", "other volumes"))
    lines.append("-" * (w0 + wv * len(names) + 50))

    def g(key):
        return [results[n].get(key) for n in names]

    def metric(label: str, key: str, nd: int = 1, values=None) -> None:
        vals = g(key) if values is None else values
        cells = [_fmt(v, nd) for v in vals]
        mine = [t for t in TARGETS if t[0] == key and t[4] in results] or [t for t in TARGETS if t[0] == key][:1]
        if not mine:
            lines.append(row(label, cells))
            return
        targeted = {t[4] for t in mine}
        for i, (_, op, limit, unit, where, _) in enumerate(mine):  # one line per target of a volume run
            verdict = _check(results[where].get(key), op, limit) if where in results else "n/a"
            others = (
                ""
                if i
                else ", ".join(f"{n} {_check(results[n].get(key), op, limit)}" for n in names if n not in targeted)
            )
            lines.append(
                row(
                    label if i == 0 else "",
                    cells if i == 0 else [""] * len(cells),
                    f"{op} {limit:g} {unit} @{where}",
                    verdict,
                    others,
                )
            )

    def cells(fn) -> list[str]:
        return [fn(results[n]) for n in names]

    phase_names = [name for name in dict.fromkeys(n for _, n in PHASES)]
    lines.append(row("volume shape", cells(lambda r: "x".join(map(str, r["shape"])))))
    lines.append(
        row(
            "occupied box / padded grid",
            cells(lambda r: f"{'x'.join(map(str, r.get('box_shape', [])))}/{r.get('padded_shape', ['?'])[0]}"),
        )
    )
    metric("spectra size, int16 (GiB)", "spectra_gib", 2)
    metric("preprocess, first open (s)", "preprocess_s", 2)
    lines.append(
        row(
            "  " + "/".join(phase_names) + " (s)",
            cells(lambda r: "/".join(_fmt(r.get("preprocess_phases", {}).get(f"{k}_s"), 1) for k in phase_names)),
        )
    )
    metric("  cache write after it, waited (s)", "cache_write_wait_s", 2)
    metric("reopen to first image, fresh process (s)", "reopen_s", 2)
    lines.append(
        row(
            "  imports/load/renderer/image (s)",
            cells(
                lambda r: "/".join(
                    _fmt(r.get("reopen_parts", {}).get(k), 2)
                    for k in ("imports_s", "load_s", "renderer_s", "first_image_s")
                )
            ),
        )
    )
    metric("peak RSS, FVR phase (GiB)", "peak_rss_gib", 2)
    metric("  peak RSS after preprocessing (GiB)", "peak_rss_build_gib", 2)
    metric("  RSS before preprocessing (GiB)", "rss_before_gib", 2)
    metric("FVR new view, preview (ms)", "fvr_view_preview_ms")
    lines.append(row("  points/slice/fft/weight (ms)", cells(lambda r: _parts(r.get("fvr_preview_parts")))))
    metric("FVR new view, final, basis (ms)", "fvr_view_final_ms")
    lines.append(row("  points/slice/fft/weight (ms)", cells(lambda r: _parts(r.get("fvr_final_parts")))))
    metric("refine the resting threshold (s)", "refine_s", 2)
    metric("FVR new view, final, refined (ms)", "fvr_view_final_exact_ms")
    metric("  p90 (ms)", "fvr_view_final_exact_p90_ms")
    lines.append(row("  points/slice/fft/weight (ms)", cells(lambda r: _parts(r.get("fvr_final_exact_parts")))))
    metric("FVR TF change, final (ms)", "fvr_tf_ms", 2)
    metric("  p90 (ms)", "fvr_tf_p90_ms", 2)
    lines.append(
        row(
            "  basis alone / with exact edges (ms)",
            cells(lambda r: f"{_fmt(r.get('fvr_tf_plain_ms'), 2)} / {_fmt(r.get('fvr_tf_bands_ms'), 2)}"),
        )
    )
    lines.append(
        row(
            "  frames with exact edges",
            cells(lambda r: f"{r.get('fvr_tf_band_frames', '-')} of {r.get('fvr_tf_frames', '-')}"),
        )
    )
    metric("one of 4 colour classes changed (ms)", "fvr_class_change_ms", 2)
    metric("  p90 (ms)", "fvr_class_change_p90_ms", 2)
    lines.append(row("  min..max (ms)", cells(lambda r: r.get("fvr_class_change_spread", "-"))))
    metric("  with exact edges (ms)", "fvr_class_change_edges_ms", 2)
    lines.append(row("    min..max (ms)", cells(lambda r: r.get("fvr_class_change_edges_spread", "-"))))
    metric("new view, basis: plain (ms)", "fvr_view_basis_ms")
    metric("  depth-cued (ms)", "fvr_depth_view_basis_ms")
    metric("  depth-cued / plain (medians)", "ratio_depth_view", 2)
    lines.append(row("    ratio min..max over pairs", cells(lambda r: r.get("ratio_depth_view_basis_pairs", "-"))))
    metric("new view, refined: plain (ms)", "fvr_view_refined_ms")
    metric("  depth-cued (ms)", "fvr_depth_view_refined_ms")
    metric("  depth-cued / plain (medians)", "ratio_depth_view_refined", 2)
    lines.append(row("    ratio min..max over pairs", cells(lambda r: r.get("ratio_depth_view_refined_pairs", "-"))))
    metric("scipy new view (ms)", "scipy_view_ms")
    metric("scipy TF change (ms)", "scipy_tf_ms")
    metric("VTK new view (ms)", "vtk_view_ms")
    metric("VTK TF change (ms)", "vtk_tf_ms")
    metric("VTK first render / setup (s)", "vtk_setup_s", 2)
    metric("scipy/FVR new view (refined)", "ratio_scipy_view")
    metric("scipy/FVR TF change", "ratio_scipy_tf")
    metric("VTK/FVR new view (FVR preview)", "ratio_vtk_view", 2)
    metric("VTK/FVR new view (FVR final, basis)", "ratio_vtk_view_final", 2)
    metric("VTK/FVR new view (FVR final, refined)", "ratio_vtk_view_final_exact", 2)
    metric("VTK/FVR TF change", "ratio_vtk_tf")
    metric("refined vs scipy rel L2 (median of views)", "agree_view_rel_l2", 3)
    metric("basis vs refined rel L2 (median of views)", "exact_vs_basis_rel_l2", 3)
    metric("FVR own error estimate (median)", "fvr_error_estimate", 3)
    metric("VTK vs FVR image correlation", "vtk_fvr_correlation", 3)
    lines.append(
        row(
            "tau / pixel mm / scipy steps per ray",
            cells(
                lambda r: f"{_fmt(r.get('tau_ref'), 0)}/{_fmt(r.get('pixel_size_mm'), 2)}/{r.get('scipy_steps', '-')}"
            ),
        )
    )
    metric("CPU used by other processes (cores)", "others_cores", 2)
    busy = [results[n].get("others_cores") for n in names]
    busy = [b for b in busy if b is not None and np.isfinite(b)]
    if busy and max(busy) > 0.25:
        lines.append(
            f"WARNING: other processes used up to {max(busy):.2f} of {os.cpu_count()} cores on average "
            "during a volume's run: timings are inflated; rerun on an idle machine"
        )
    for n in names:
        if "vtk_error" in results[n]:
            lines.append(f"VTK failed on {n}: {results[n]['vtk_error']}")
        if "reopen_error" in results[n]:
            lines.append(f"reopen failed on {n}: {results[n]['reopen_error']}")
        elif "reopen_from_cache" in results[n] and not results[n]["reopen_from_cache"]:
            lines.append(f"WARNING: the reopen of {n} did not use the cache (it rebuilt)")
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
def source_path(name: str, data_dir: Path | None, scratch: Path) -> Path | None:
    """The file a benchmark volume is read from (None for the synthetic one)."""
    rel = VOLUMES[name][0]
    if rel is None:
        return scratch / "synthetic.nrrd"
    if name == "ct600":
        made = sorted(scratch.glob("ct_*_HU.nrrd"))
        return made[0] if made else None
    return Path(data_dir or DATA_DIR) / rel


def _worker(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory(prefix="fvr-bench-") as tmp:
        scratch = Path(tmp)
        volume, how = load_volume(args.worker, args.data_dir, scratch)
        size = args.image_size or IMAGE_SIZES.get(args.worker, 256)
        scipy = not args.no_scipy and (args.worker != "ct600" or args.scipy_ct600)
        res = run_volume(
            volume,
            basis=args.basis,
            n_spectra=args.n_spectra,
            image_size=size,
            repeats=args.repeats,
            tf_repeats=args.tf_repeats,
            preprocess_repeats=args.preprocess_repeats,
            seed=args.seed,
            scipy=scipy,
            vtk=not args.no_vtk,
            source=source_path(args.worker, args.data_dir, scratch),
            scratch=scratch,
        )
    res["loader"] = how
    Path(args.json).write_text(json.dumps(res, default=float))
    return 0


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--volumes",
        nargs="+",
        default=list(DEFAULT_VOLUMES),
        choices=list(VOLUMES),
        help="volumes to run, each in its own subprocess (default: bonsai head ct600)",
    )
    p.add_argument("--repeats", type=int, default=7, help="distinct random rotations per new-view median (7)")
    p.add_argument("--tf-repeats", type=int, default=40, help="thresholds per TF-change median (40)")
    p.add_argument("--preprocess-repeats", type=int, default=1, help="preprocessing runs per volume (1)")
    p.add_argument(
        "--image-size",
        type=int,
        default=0,
        help="final image size in pixels (default 0: 512 for the CTs, 256 for the others)",
    )
    p.add_argument("--basis", choices=["svd", "fourier"], default="svd")
    p.add_argument("--n-spectra", type=int, default=9, help="complex spectra M (9; fourier: t = M - 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--data-dir", type=Path, default=None, help=f"shared data folder (default {DATA_DIR})")
    p.add_argument("--no-scipy", action="store_true", help="skip the scipy baseline")
    p.add_argument("--no-vtk", action="store_true", help="skip the VTK baseline")
    p.add_argument(
        "--scipy-ct600",
        action="store_true",
        help="also run the scipy baseline on ct600 (minutes: it is skipped by default)",
    )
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
    forwarded = [
        "--repeats",
        str(args.repeats),
        "--tf-repeats",
        str(args.tf_repeats),
        "--preprocess-repeats",
        str(args.preprocess_repeats),
        "--image-size",
        str(args.image_size),
        "--basis",
        args.basis,
        "--n-spectra",
        str(args.n_spectra),
        "--seed",
        str(args.seed),
    ]
    if args.data_dir:
        forwarded += ["--data-dir", str(args.data_dir)]
    if args.no_scipy:
        forwarded.append("--no-scipy")
    if args.no_vtk:
        forwarded.append("--no-vtk")
    if args.scipy_ct600:
        forwarded.append("--scipy-ct600")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.volumes:
            out = Path(tmp) / f"{name}.json"
            print(f"[bench] {name}: running in a fresh process ...", file=sys.stderr, flush=True)
            t0 = time.perf_counter()
            proc = subprocess.run(
                [sys.executable, str(Path(__file__).resolve()), "--worker", name, "--json", str(out), *forwarded],
                cwd=str(ROOT),
            )
            if proc.returncode != 0 or not out.exists():
                print(f"[bench] {name}: worker failed (exit {proc.returncode})", file=sys.stderr)
                continue
            results[name] = json.loads(out.read_text())
            print(f"[bench] {name}: done in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    if not results:
        print("no volume finished", file=sys.stderr)
        return 1
    vtk_runs = [r for r in results.values() if "vtk_window" in r]
    meta = {
        "basis": args.basis,
        "n_spectra": args.n_spectra,
        "image_size": args.image_size,
        "repeats": args.repeats,
        "tf_repeats": args.tf_repeats,
        "host": host_text(),
    }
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
