"""The paper's figure 2 setting: each volume at four thresholds, front and side, one display window per volume.

    python benchmarks/paper_figures.py OUT_DIR [--volumes vh_head engine bonsai]

Writes ``OUT_DIR/<volume>_paper_thresholds.png`` (rows: anterior, left; columns: rising tau) and prints the
mean line integral of each image (it must fall as tau rises).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from fvr_core import FourierRenderer, TransferFunction, named_view
from fvr_core.io import load_volume

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SETS = {
    "vh_head": ("visible_human_female_head_512x512x234_HU.nrrd", (10, 30, 50, 70)),
    "engine": ("open_scivis/engine.nii.gz", (40, 80, 120, 160)),
    "bonsai": ("open_scivis/bonsai.nii.gz", (10, 30, 50, 70)),
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("out", type=Path)
    p.add_argument("--volumes", nargs="+", default=list(SETS), choices=list(SETS))
    p.add_argument("--size", type=int, default=384)
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    for name in a.volumes:
        rel, fracs = SETS[name]
        vol = load_volume(DATA / rel)
        lo, hi = vol.value_range()
        r = FourierRenderer(vol, n_spectra=9, image_size=a.size)
        tiles, means = [], []
        for view in ("anterior", "left"):
            row = []
            for f in fracs:
                tau = lo + f / 255.0 * (hi - lo)
                tf = TransferFunction.threshold(tau)
                r.refine(tf)
                img = r.render(named_view(view), tf).image
                row.append((f, tau, img))
                means.append((view, f, tau, float(img.mean())))
            tiles.append(row)
        top = max(float(np.percentile(t[2], 99.8)) for t in tiles[0][:1] + tiles[1][:1])
        s = a.size
        sheet = Image.new("L", (4 * s, 2 * s + 20), 0)
        draw = ImageDraw.Draw(sheet)
        for ri, row in enumerate(tiles):
            for ci, (f, tau, img) in enumerate(row):
                u8 = np.clip(img / top * 255, 0, 255).astype(np.uint8)
                sheet.paste(Image.fromarray(u8), (ci * s, 20 + ri * s))
                if ri == 0:
                    draw.text((ci * s + 4, 4), f"tau = {f}/255 ({tau:.0f})", fill=255)
        path = a.out / f"{name}_paper_thresholds.png"
        sheet.save(path)
        print(path)
        for view, f, tau, m in means:
            print(f"  {name} {view:9s} tau {f:3d}/255 = {tau:7.1f}: mean line integral {m:10.1f}")
        del r
    return 0


if __name__ == "__main__":
    sys.exit(main())
