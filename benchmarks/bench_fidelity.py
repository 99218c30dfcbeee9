"""Fidelity table: relative L2 error of FVR images against the exact spatial-domain threshold projection.

For each volume, basis (at equal memory: 9 complex spectra) and threshold, front (anterior) and side (left)
views are rendered at voxel resolution and compared with the direct sum of the exactly classified volume:
``drag`` is what the viewer shows while the threshold moves (the basis, with exact edges for the SVD basis
unless --no-exact-edges), ``settled`` after ``FourierRenderer.refine`` (what it shows once the threshold
rests), ``estimate`` the engine's own estimate of the drag error.

    python benchmarks/bench_fidelity.py [--volumes ...] [--bases svd fourier] [--band-budget N]
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

from fvr_core import FourierRenderer, TransferFunction, named_view
from fvr_core.bands import DEFAULT_BAND_BUDGET
from fvr_core.io import load_volume
from fvr_core.reference import aligned_geometry, classified, exact_projection, relative_error
from fvr_core.renderer import BAND_MIN_GAIN

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
HU_TAUS = (-300.0, 100.0, 300.0, 700.0)
VOLUMES = {
    "engine": ("open_scivis/engine.nii.gz", (40, 80, 120, 160)),  # fractions /255 of the value range
    "bonsai": ("open_scivis/bonsai.nii.gz", (10, 30, 50, 70)),
    "vh_head": ("visible_human_female_head_512x512x234_HU.nrrd", HU_TAUS),
    "ct_cropped": ("totalsegmentator/ct_cropped.nii.gz", HU_TAUS),
    "example_ct": ("totalsegmentator/example_ct.nii.gz", HU_TAUS),
}


def thresholds(vol, spec) -> list[float]:
    if spec is HU_TAUS:
        return list(HU_TAUS)
    lo, hi = vol.value_range()
    return [lo + f / 255.0 * (hi - lo) for f in spec]


def run(
    names: list[str],
    bases: list[str],
    n_spectra: int,
    exact_edges: bool = True,
    band_budget: int = DEFAULT_BAND_BUDGET,
    band_min_gain: float = BAND_MIN_GAIN,
) -> list[tuple]:
    rows = []
    for name in names:
        rel, spec = VOLUMES[name]
        path = DATA / rel
        if not path.exists():
            print(f"# {name}: {path} missing, skipped", flush=True)
            continue
        vol = load_volume(path)
        for basis in bases:
            t0 = time.perf_counter()
            r = FourierRenderer(
                vol,
                basis=basis,
                n_spectra=n_spectra,
                exact_edges=exact_edges,
                band_budget=band_budget,
                band_min_gain=band_min_gain,
            )
            prep = time.perf_counter() - t0
            for tau in thresholds(vol, spec):
                tf = TransferFunction.threshold(tau)
                cls = classified(vol, tf, r.floor)
                res = {}
                for view in ("anterior", "left"):
                    rot = named_view(view)
                    geo = aligned_geometry(vol, rot)
                    kw = dict(pixel_size=geo.pixel_size, image_size=geo.shape[0], centre=geo.centre)
                    drag = r.render(rot, tf, **kw)
                    ref = exact_projection(vol, drag.geometry, cls)
                    res[view] = [
                        relative_error(drag.image, ref),
                        r.error_estimate(rot, tf)["image_relative_error"],
                        ref,
                        drag.timings["band_voxels"] > 0,
                    ]
                t1 = time.perf_counter()
                r.refine(tf)
                refine_s = time.perf_counter() - t1
                for view in ("anterior", "left"):
                    rot = named_view(view)
                    geo = aligned_geometry(vol, rot)
                    settled = r.render(rot, tf, pixel_size=geo.pixel_size, image_size=geo.shape[0], centre=geo.centre)
                    err_drag, est, ref, banded = res[view]
                    row = (
                        name,
                        basis,
                        view,
                        tau,
                        err_drag,
                        relative_error(settled.image, ref),
                        est,
                        prep,
                        refine_s,
                        "on " if banded else "off",
                    )
                    rows.append(row)
                    name_, basis_, view_, tau_, drag_, settled_, est_, prep_, refine_, edges_ = row
                    print(
                        f"{name_:<11s} {basis_:<8s} {view_:<9s} {tau_:8.1f}  drag {drag_:.4f}  settled {settled_:.5f}"
                        f"  estimate {est_:.4f}  (prep {prep_:.1f}s, refine {refine_:.2f}s, edges {edges_})",
                        flush=True,
                    )
            del r
            gc.collect()
    return rows


def summary(rows: list[tuple]) -> None:
    print("\nmax error over front+side views, 9 complex spectra (drag = while the threshold moves / settled = refined)")
    keys = sorted({(r[0], r[1]) for r in rows}, key=lambda k: (list(VOLUMES).index(k[0]), k[1]))
    for vol, basis in keys:
        sel = [r for r in rows if r[0] == vol and r[1] == basis]
        taus = sorted({r[3] for r in sel})
        cells = []
        for tau in taus:
            s = [r for r in sel if r[3] == tau]
            drag, settled = 100 * max(r[4] for r in s), 100 * max(r[5] for r in s)
            cells.append(f"{tau:7.1f}: {drag:5.1f}% / {settled:6.3f}%")
        print(f"{vol:11s} {basis:8s} " + " | ".join(cells))
    hu = [r for r in rows if r[3] in HU_TAUS and VOLUMES[r[0]][1] is HU_TAUS and r[1] == "svd"]
    if hu:
        worst_drag = max(r[4] for r in hu)
        worst_settled = max(r[5] for r in hu)
        print(
            f"\ndefault basis (svd) on HU CTs at tau = -300/100/300/700, front and side: worst drag error "
            f"{100 * worst_drag:.1f} % ({'PASS' if worst_drag <= 0.05 else 'FAIL'} <= 5 %), worst settled error "
            f"{100 * worst_settled:.3f} % ({'PASS' if worst_settled <= 0.05 else 'FAIL'} <= 5 %)"
        )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--volumes", nargs="+", default=list(VOLUMES), choices=list(VOLUMES))
    p.add_argument("--bases", nargs="+", default=["svd", "fourier"], choices=["svd", "fourier"])
    p.add_argument("--spectra", type=int, default=9)
    p.add_argument("--no-exact-edges", action="store_true", help="the SVD basis alone while dragging")
    p.add_argument("--band-budget", type=int, default=DEFAULT_BAND_BUDGET, help="voxels corrected per edge")
    p.add_argument(
        "--band-min-gain",
        type=float,
        default=BAND_MIN_GAIN,
        help=f"correct the bands only where they hold this share of the classified mass ({BAND_MIN_GAIN})",
    )
    args = p.parse_args(argv)
    edges = (
        f"at most {args.band_budget} voxels per edge, where the bands hold more than {args.band_min_gain:g} "
        "of the classified mass"
    )
    print(f"# exact edges: {'off' if args.no_exact_edges else edges}")
    summary(run(args.volumes, args.bases, args.spectra, not args.no_exact_edges, args.band_budget, args.band_min_gain))
    return 0


if __name__ == "__main__":
    sys.exit(main())
