#!/usr/bin/env python
"""Is an exponential depth cue worth a second gather pass? (issue 19). Spatial-domain exact projections only.

The product's depth cue weights each line integral by a linear ramp in d = z - z_near (z the depth in mm along
the view, ``fvr_core.depth``): 1 - s d / D, D = z_far - z_near the depth extent of what the transfer function
keeps (``depth_range``). The exponential cue with the same far/near ratio 1 - s is exp(-mu d), mu = -ln(1 - s) / D.
For each volume, view and s this prints how far three images that the Fourier route can make lie from the exact
exponential-cued projection P_exp:

* E_lin: the product's ramp at the same s (what the renderer ships; no extra cost),
* E_fit: the linear ramp a + b d fitted to exp(-mu d) over [0, D] in least squares (the existing ramp with other
  (a, b), ``depth_cued_frame(weights=...)``: no extra cost),
* E_quad: the quadratic a + b d + c d^2 fitted likewise (needs the spectrum's second derivative along the view).

Each as the relative L2 difference ||P - P_exp|| / ||P_exp|| and the peak |P - P_exp| over the peak of P_exp, in %.
The projections are ``fvr_core.reference.depth_weighted_projections`` of the classified voxels
(``reference.classified``): along an index axis the voxel columns, each voxel weighted at its depth; obliquely
trilinear samples every half voxel, each weighted at its depth. The moments (weights 1, d, d^2) and the four
exponentials come from one pass over the rays, so every ramp is a combination of exact moment images.

    python benchmarks/bench_depth_shape.py           # head CT (every 2nd voxel, 2 mm) at 300 HU, bonsai (minutes)
    python benchmarks/bench_depth_shape.py --quick   # the head phantom at 48 x 48 x 42 (seconds)
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from fvr_core import TransferFunction, Volume, named_view, view_from_angles  # noqa: E402
from fvr_core.depth import depth_range, ramp  # noqa: E402
from fvr_core.reference import classified, depth_weighted_projections, relative_error  # noqa: E402
from fvr_core.renderer import ImageGeometry  # noqa: E402
from fvr_core.scan import scan_volume  # noqa: E402
from fvr_core.transfer import default_floor  # noqa: E402

STRENGTHS = (0.25, 0.5, 0.75, 0.9)
VIEWS = {"front": named_view("anterior"), "side": named_view("left"), "oblique": view_from_angles(37.0, -23.0)}
DATA = ROOT.parent / "shared" / "data"


def fit_exponential(k: float, degree: int) -> np.ndarray:
    """Coefficients c_0..c_degree of the polynomial in x = d / D in [0, 1] nearest exp(-k x) in L2 on [0, 1]
    (normal equations with 64-point Gauss-Legendre moments: exact to rounding at these degrees)."""
    t, w = np.polynomial.legendre.leggauss(64)
    x, w = (t + 1.0) / 2.0, w / 2.0
    basis = np.stack([x**i for i in range(degree + 1)])
    gram = (basis * w) @ basis.T
    rhs = (basis * w) @ np.exp(-k * x)
    return np.linalg.solve(gram, rhs)


def image_geometry(volume: Volume, rotation: np.ndarray) -> ImageGeometry:
    """The view through the volume's centre (the product's default image centre), pixels of the finest spacing,
    large enough for the volume's diagonal (nothing falls outside)."""
    centre = volume.world_from_index((np.asarray(volume.shape, float) - 1.0) / 2.0)
    px = float(min(volume.spacing))
    n = int(math.ceil(volume.diagonal / px)) + 2
    return ImageGeometry(np.asarray(rotation, float), centre, px, (n, n))


def measure(name: str, volume: Volume, transfer: TransferFunction) -> list[list[str]]:
    """One row per view and strength: D and the three differences (L2 %, peak %)."""
    found = scan_volume(volume.data, lambda vmin: default_floor(volume.units, vmin))
    values = classified(volume, transfer, found.floor)
    # what depth_range reads: the volume, its floor and its box above the floor
    box = SimpleNamespace(volume=volume, box_lo=found.box_lo, box_shape=found.box_shape, floor=found.floor)
    rows = []
    for view, rotation in VIEWS.items():
        geo = image_geometry(volume, rotation)
        z0, z1 = depth_range(box, geo, [transfer])  # type: ignore[arg-type]  # the kept object's depth
        depth = z1 - z0
        ks = [-math.log(1.0 - s) for s in STRENGTHS]  # mu D
        weights = [lambda z, p=p, z0=z0, dz=depth: ((z - z0) / dz) ** p for p in range(3)]
        weights += [lambda z, k=k, z0=z0, dz=depth: np.exp(-k * (z - z0) / dz) for k in ks]
        t0 = time.perf_counter()
        images = depth_weighted_projections(volume, geo, values, weights)
        secs = time.perf_counter() - t0
        moments, exps = images[:3], images[3:]
        for s, k, p_exp in zip(STRENGTHS, ks, exps):
            a, b = ramp(s, z0, z1)
            assert abs(a + b * z0 - 1.0) < 1e-9 and abs(a + b * z1 - (1.0 - s)) < 1e-9
            shipped = moments[0] - s * moments[1]  # 1 - s d / D: the product's ramp at this s
            lin = np.tensordot(fit_exponential(k, 1), moments[:2], axes=1)
            quad = np.tensordot(fit_exponential(k, 2), moments, axes=1)
            peak = float(p_exp.max())
            cells = [name, view, f"{depth:.0f}", f"{s:.2f}"]
            for approx in (shipped, lin, quad):
                cells.append(
                    f"{100 * relative_error(approx, p_exp):.2f} ({100 * np.abs(approx - p_exp).max() / peak:.2f})"
                )
            cells.append(f"{secs:.0f}")
            rows.append(cells)
            print("| " + " | ".join(cells) + " |", flush=True)
    return rows


def weight_table() -> None:
    """The weight curves themselves: the largest |w - exp(-mu d)| over [0, D] of each ramp, per s."""
    x = np.linspace(0.0, 1.0, 2001)
    print("\n| s | max weight error: shipped ramp | fitted line | fitted quadratic |")
    print("|---|---|---|---|")
    for s in STRENGTHS:
        k = -math.log(1.0 - s)
        e = np.exp(-k * x)
        lin = np.polyval(fit_exponential(k, 1)[::-1], x)
        quad = np.polyval(fit_exponential(k, 2)[::-1], x)
        errs = (np.abs(1 - s * x - e).max(), np.abs(lin - e).max(), np.abs(quad - e).max())
        print(f"| {s:.2f} | " + " | ".join(f"{v:.4f}" for v in errs) + " |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="the head phantom at 48 x 48 x 42 only (seconds)")
    parser.add_argument("--data", type=Path, default=DATA, help=f"the shared data folder (default {DATA})")
    args = parser.parse_args(argv)
    print("| volume | view | D mm | s | E_lin % (peak %) | E_fit % (peak %) | E_quad % (peak %) | projections s |")
    print("|---|---|---|---|---|---|---|---|")
    if args.quick:
        from fvr_core.phantom import head_phantom

        measure("phantom 48x48x42", head_phantom((48, 48, 42), (4.0, 4.0, 5.0)), TransferFunction.threshold(300.0))
    else:
        from fvr_core.io import load_volume

        head = load_volume(args.data / "visible_human_female_head_512x512x234_HU.nrrd", downsample=2)
        measure("head CT /2, 300 HU", head, TransferFunction.threshold(300.0))
        bonsai = load_volume(args.data / "open_scivis" / "bonsai.nii.gz")
        lo, hi = (float(v) for v in bonsai.value_range())
        tau = lo + 0.3 * (hi - lo)  # bench_engine's reference threshold
        measure(f"bonsai, {tau:.0f}", bonsai, TransferFunction.threshold(tau))
    weight_table()
    return 0


if __name__ == "__main__":
    sys.exit(main())
