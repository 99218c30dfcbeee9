"""Ringing table (issue 14): the shown image against the exact projection averaged over each pixel's footprint.

For each volume, threshold and view (front, side), the settled frame on the viewer's default geometry (256^2 over
the diagonal) and on the data's resolution (``fitted_geometry``) is compared with ``F``
(``fvr_core.reference.footprint_projection``, the band-limited voxel model) and ``S`` (``exact_projection`` with
4 x 4 rays per pixel, the trilinear voxels). ``E/P`` is ``fvr_core.reference.ringing`` against S (energy and peak
where S is empty), ``L2F`` the relative L2 distance to F; for F itself, the untapered footprint filter (clipped at
0, the default before issue 14) and ``suppress_ringing`` (the default now). The table in ``fvr_core.antialias``
comes from this run (with ``--volumes head``: about 6 min for the head's first spectra, then 1-2 min a threshold).

    python benchmarks/bench_ringing.py [--volumes head bonsai phantom] [--cache DIR]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from fvr_core import FourierRenderer, TransferFunction, named_view
from fvr_core.antialias import edge_power, footprint_filter, ringing_sigma, suppress_ringing
from fvr_core.cache import SpectraCache
from fvr_core.io import load_volume
from fvr_core.phantom import head_phantom
from fvr_core.reference import classified, exact_projection, footprint_projection, relative_error, ringing
from fvr_core.renderer import View

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
VOLUMES = {
    "head": ("visible_human_female_head_512x512x234_HU.nrrd", (300.0, 1500.0, 2900.0, 3063.0)),
    "bonsai": ("open_scivis/bonsai.nii.gz", (30.0, 70.0)),  # fractions /255 of the value range
    "phantom": (None, (300.0, 2400.0)),
}


def run(names: list[str], cache: str | None) -> None:
    print(
        f"{'case':<34s} {'vpp':>4s} {'edge':>5s} {'sigma':>5s} | {'F E/P':>11s} | {'old E/P':>11s} {'L2F':>5s} | "
        f"{'new E/P':>11s} {'L2F':>5s}"
    )
    for name in names:
        rel, taus = VOLUMES[name]
        if rel is None:
            vol = head_phantom((96, 96, 96))
        else:
            if not (DATA / rel).exists():
                print(f"# {name}: {DATA / rel} missing, skipped", flush=True)
                continue
            vol = load_volume(DATA / rel)
        if name == "bonsai":
            lo, hi = vol.value_range()
            taus = tuple(lo + f / 255.0 * (hi - lo) for f in taus)
        r = FourierRenderer(vol, cache=SpectraCache(cache) if cache else None)
        for tau in taus:
            tf = TransferFunction.threshold(tau)
            r.refine(tf)
            cls = classified(vol, tf, r.floor)
            for view in ("anterior", "left"):
                rot = named_view(view)
                for gname in ("diag256", "fitted"):
                    geo = r.geometry(rot, image_size=256) if gname == "diag256" else r.fitted_geometry(rot)
                    work = r.working_geometry(geo)  # the image the filter sees (before any crop)
                    img = View(r, work).render(tf).image
                    ref_f, ref_s = footprint_projection(vol, work, cls), exact_projection(vol, work, cls, 4)
                    vpp = r.voxels_per_pixel(work)
                    old, new = np.maximum(footprint_filter(img), 0.0), suppress_ringing(img, vpp)
                    edge = edge_power(np.fft.rfft2(img), img.shape)
                    cells = []
                    for im in (ref_f, old, new):
                        e, p = ringing(im, ref_s)
                        cells.append(f"{e:.3f}/{p:.3f}" + ("" if im is ref_f else f" {relative_error(im, ref_f):.3f}"))
                    print(
                        f"{name} {tau:g} {view[:4]} {gname:<8s}".ljust(34) + f" {vpp:4.2f} {edge:5.3f} "
                        f"{ringing_sigma(edge, vpp):5.2f} | " + " | ".join(cells),
                        flush=True,
                    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--volumes", nargs="+", default=list(VOLUMES), choices=list(VOLUMES))
    p.add_argument("--cache", default=None, metavar="DIR", help="a spectra cache folder (the head's first build)")
    args = p.parse_args(argv)
    run(args.volumes, args.cache)
    return 0


if __name__ == "__main__":
    sys.exit(main())
