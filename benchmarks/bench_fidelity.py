"""Fidelity table: FVR images against the exact spatial projection, the band-limited one and the footprint average.

For each volume and threshold, front (anterior) and side (left) views are rendered on three geometries:
``aligned`` (pixel centres on voxel columns, pixels of the voxel spacing), ``fitted`` (what ``fvr render`` gives
by default: the data's resolution over the view's projected extent) and ``diag256`` (256 pixels over the
volume's diagonal, the renderer's own default). Each frame is compared with three references
(``fvr_core.reference``):

* ``E``, the exact spatial projection at the pixel centres (voxel columns, bilinear in-plane);
* ``B``, the projection of the band-limited voxel model band-limited to the pixel grid (FINUFFT, or exact sums);
* ``F``, the projection of the band-limited voxel model averaged over each pixel's footprint (every frequency of
  the voxels, folded back by the pixels as a detector does): what the accuracy readout covers;
* ``S``, the exact spatial projection (trilinear voxels) averaged over each pixel's footprint (4 x 4 rays): the
  same with another model of the volume between its voxels; where the pixels are about as fine as the voxels
  the two models differ by several per cent at sharp edges, which no readout here counts.

``drag`` is what the viewer shows while the threshold moves (the basis, with exact edges), ``settled`` after
``FourierRenderer.refine``; ``shown`` is the settled frame through ``suppress_ringing`` (View > Suppress
ringing, on by default). ``est`` is the readout (``FourierRenderer.error_estimate`` with the frame) and
``ratio`` = est / measured error against F (each for the unfiltered drag, the shown drag and the shown settled
frame). One PASS/FAIL line per target of issue 14 ends the run.

    python benchmarks/bench_fidelity.py [--volumes ...] [--downsample N] [--geometries aligned fitted diag256]
"""

from __future__ import annotations

import argparse
import gc
import math
import sys
import time
from pathlib import Path

import numpy as np

from fvr_core import FourierRenderer, TransferFunction, named_view
from fvr_core.io import load_volume
from fvr_core.reference import (
    aligned_geometry,
    bandlimited_projection,
    classified,
    exact_projection,
    footprint_projection,
    relative_error,
)
from fvr_core.renderer import View

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
HU_TAUS = (-300.0, 100.0, 300.0, 700.0)
VOLUMES = {
    "engine": ("open_scivis/engine.nii.gz", (40, 80, 120, 160)),  # fractions /255 of the value range
    "bonsai": ("open_scivis/bonsai.nii.gz", (10, 30, 50, 70)),
    "vh_head": ("visible_human_female_head_512x512x234_HU.nrrd", HU_TAUS),
    "ct_cropped": ("totalsegmentator/ct_cropped.nii.gz", HU_TAUS),
    "example_ct": ("totalsegmentator/example_ct.nii.gz", HU_TAUS),
}
GEOMETRIES = ("aligned", "fitted", "diag256")
DRAG_TARGET = 0.02  # issue 14: dragged frames within 2 % of the exact spatial projection at the HU thresholds
SETTLED_TARGET = 1e-3  # settled frames within 1e-3 of the band-limited projection
RATIO_OVER, RATIO_UNDER = 2.0, 1.5  # the estimate within 2x, never under the measured error by more than 1.5x


def thresholds(vol, spec) -> list[float]:
    if spec is HU_TAUS:
        return list(HU_TAUS)
    lo, hi = vol.value_range()
    return [lo + f / 255.0 * (hi - lo) for f in spec]


def geometry_of(r: FourierRenderer, vol, rot: np.ndarray, name: str):
    if name == "aligned":
        return aligned_geometry(vol, rot)
    if name == "fitted":
        return r.fitted_geometry(rot)
    return r.geometry(rot, image_size=256)


def run(names: list[str], geometries: list[str], downsample: int = 1) -> list[dict]:
    rows: list[dict] = []
    for name in names:
        rel, spec = VOLUMES[name]
        path = DATA / rel
        if not path.exists():
            print(f"# {name}: {path} missing, skipped", flush=True)
            continue
        vol = load_volume(path, downsample=downsample) if downsample > 1 else load_volume(path)
        t0 = time.perf_counter()
        r = FourierRenderer(vol, cache=None)
        print(
            f"# {name}: {vol.shape} voxels of {tuple(round(s, 3) for s in vol.spacing)} mm, "
            f"prep {time.perf_counter() - t0:.1f} s",
            flush=True,
        )
        for tau in thresholds(vol, spec):
            tf = TransferFunction.threshold(tau)
            cls = classified(vol, tf, r.floor)
            cases = []
            for view in ("anterior", "left"):
                rot = named_view(view)
                for gname in geometries:
                    geo = geometry_of(r, vol, rot, gname)
                    drag = View(r, geo).render(tf)
                    dshown = View(r, geo).render(tf, antialias=True)  # what the viewer shows while dragging
                    est = (r.error_estimate(rot, tf, drag), r.error_estimate(rot, tf, dshown))
                    cases.append((view, gname, rot, geo, drag, dshown, est))
            r.refine(tf)
            for view, gname, rot, geo, drag, dshown, (est_drag, est_dshown) in cases:
                work = r.working_geometry(geo)
                ref_e = exact_projection(vol, geo, cls)
                ref_b = bandlimited_projection(vol, geo, cls, period=work.shape)
                ref_f = footprint_projection(vol, geo, cls, period=work.shape)
                ref_s = exact_projection(vol, geo, cls, supersample=4)
                settled = View(r, geo).render(tf)
                shown = View(r, geo).render(tf, antialias=True)
                est_settled = r.error_estimate(rot, tf, shown)["image_relative_error"]
                row = dict(
                    volume=name,
                    view=view,
                    geometry=gname,
                    tau=tau,
                    hu=spec is HU_TAUS,
                    drag_e=relative_error(drag.image, ref_e),
                    drag_b=relative_error(drag.image, ref_b),
                    settled_e=relative_error(settled.image, ref_e),
                    settled_b=relative_error(settled.image, ref_b),
                    settled_f=relative_error(settled.image, ref_f),
                    shown_f=relative_error(shown.image, ref_f),
                    settled_s=relative_error(settled.image, ref_s),
                    shown_s=relative_error(shown.image, ref_s),
                    est_drag=est_drag["image_relative_error"],
                    drag_f=relative_error(drag.image, ref_f),
                    dshown_f=relative_error(dshown.image, ref_f),
                    est_dshown=est_dshown["image_relative_error"],
                    est_shown=est_settled,
                )
                rows.append(row)
                print(
                    f"{name:<10s} {view[:4]} {gname:<7s} {tau:7.1f} {geo.shape[1]:4d}x{geo.shape[0]:<4d} "
                    f"{geo.pixel_size:5.2f}mm | drag E {row['drag_e']:.4f} B {row['drag_b']:.4f} "
                    f"F {row['drag_f']:.4f} est {row['est_drag']:.4f} ratio {row['est_drag'] / row['drag_f']:.2f}; "
                    f"shown F {row['dshown_f']:.4f} est {row['est_dshown']:.4f} "
                    f"ratio {row['est_dshown'] / row['dshown_f']:.2f} | settled E {row['settled_e']:.4f} "
                    f"B {row['settled_b']:.5f} F {row['settled_f']:.4f}; shown F {row['shown_f']:.4f} "
                    f"est {est_settled:.4f} ratio {est_settled / row['shown_f']:.2f} | "
                    f"S: settled {row['settled_s']:.4f} shown {row['shown_s']:.4f}",
                    flush=True,
                )
        del r
        gc.collect()
    return rows


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def summary(rows: list[dict]) -> None:
    if not rows:
        return
    hu = [r for r in rows if r["hu"] and r["geometry"] == "aligned"]
    if hu:
        worst = max(hu, key=lambda r: r["drag_e"])
        print(
            f"\n{verdict(worst['drag_e'] <= DRAG_TARGET)}: dragged frames <= 2 % of the exact spatial projection at "
            f"tau = -300/100/300/700 HU, front and side, voxel-aligned: worst {100 * worst['drag_e']:.2f} % "
            f"({worst['volume']} {worst['view']} {worst['tau']:g})"
        )
    for geo in sorted({r["geometry"] for r in rows}):
        sel = [r for r in rows if r["geometry"] == geo]
        worst = max(sel, key=lambda r: r["settled_b"])
        print(
            f"{verdict(worst['settled_b'] <= SETTLED_TARGET)}: settled frames <= 1e-3 of the band-limited "
            f"projection ({geo}): worst {worst['settled_b']:.2e} ({worst['volume']} {worst['view']} {worst['tau']:g})"
        )
    names = {"est_drag": "dragged", "est_dshown": "shown dragged", "est_shown": "shown settled"}
    for key, meas in (("est_drag", "drag_f"), ("est_dshown", "dshown_f"), ("est_shown", "shown_f")):
        ratios = [r[key] / r[meas] for r in rows if r[meas] > 0 and math.isfinite(r[key])]
        if not ratios:
            continue
        lo, hi = min(ratios), max(ratios)
        what = names[key]
        print(
            f"{verdict(lo >= 1 / RATIO_UNDER)}: estimate of {what} frames never under the error against the "
            f"footprint average by more than 1.5x: lowest ratio {lo:.2f}"
        )
        print(f"{verdict(hi <= RATIO_OVER)}: estimate of {what} frames within 2x above it: highest ratio {hi:.2f}")
    for ref in ("f", "s"):
        better = sum(r[f"shown_{ref}"] < r[f"settled_{ref}"] for r in rows)
        print(
            f"footprint filter (shown) nearer {ref.upper()} than the unfiltered settled frame in {better} of "
            f"{len(rows)} cases (median {100 * float(np.median([r[f'shown_{ref}'] for r in rows])):.2f} % vs "
            f"{100 * float(np.median([r[f'settled_{ref}'] for r in rows])):.2f} %)"
        )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--volumes", nargs="+", default=list(VOLUMES), choices=list(VOLUMES))
    p.add_argument("--geometries", nargs="+", default=list(GEOMETRIES), choices=list(GEOMETRIES))
    p.add_argument("--downsample", type=int, default=1, metavar="N", help="keep every N-th voxel (faster)")
    args = p.parse_args(argv)
    if args.downsample < 1:
        p.error(f"--downsample must be 1 or more, got {args.downsample}")
    summary(run(args.volumes, args.geometries, args.downsample))
    return 0


if __name__ == "__main__":
    sys.exit(main())
