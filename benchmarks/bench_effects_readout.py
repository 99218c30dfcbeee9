"""The effects' accuracy readout (EffectsView.estimate) against the measured error: depth cue, shading and both,
dragged (from the basis) and settled (refined), against fvr_core.reference.footprint_projection of the
ramp-weighted classified voxels (the projection averaged over each pixel's footprint: what the readout estimates,
its pixels' ringing and resolution included), shaded as the frame is (docs/method.md, "The error estimate").

    python benchmarks/bench_effects_readout.py phantom   # the head phantom, 96 x 96 x 84 at 128^2 (a minute)
    python benchmarks/bench_effects_readout.py ct        # the Visible Human head CT downsampled 4x at 160^2

Prints a Markdown table: measured %, estimated %, their ratio, the shading gain where it is used.
"""

import sys

import numpy as np

from fvr_core import FourierRenderer, TransferFunction, named_view, view_from_angles
from fvr_core.depth import depth_range, ramp
from fvr_core.effects import Effects, EffectsRequest, EffectsView
from fvr_core.reference import classified, footprint_projection, relative_error
from fvr_core.shading import shade


def vox_z(vol, geo) -> np.ndarray:
    """Each voxel's depth z (mm) along the view from the image plane through the image centre."""
    ijk = np.indices(vol.shape).reshape(3, -1).T.astype(float)
    return ((vol.world_from_index(ijk) - geo.centre) @ geo.view_direction).reshape(vol.shape)


EFFECTS = {
    "depth 0.7": Effects(depth=0.7),
    "shade 3px": Effects(relief_px=3.0),
    "depth+shade": Effects(depth=0.7, relief_px=3.0),
}


def run(name, vol, tfs, rots, size) -> None:
    r = FourierRenderer(vol, cache=None, image_size=size)
    ev = EffectsView(r)
    for tf in tfs:
        refs = {}
        for settled in (False, True):
            for rname, rot in rots:
                geo = r.geometry(rot, "final", size)
                if rname not in refs:
                    period = r.working_geometry(geo).shape
                    a, b = ramp(0.7, *depth_range(r, geo, [tf]))
                    cls = classified(vol, tf, r.floor)
                    refs[rname] = (
                        footprint_projection(vol, geo, cls, period=period),
                        footprint_projection(vol, geo, cls * (a + b * vox_z(vol, geo)), period=period),
                    )
                for ename, eff in EFFECTS.items():
                    req = EffectsRequest(rot, tf, "final", size, False, effects=eff)
                    frame = ev.render(req, settle=(lambda: False) if settled else None)
                    assert frame.exact == settled, (frame.exact, settled)
                    base = refs[rname][1 if eff.depth > 0 else 0]
                    ref = (
                        shade(base, geo.pixel_size, eff.light_deg, eff.relief_px * geo.pixel_size)
                        if eff.relief_px
                        else base
                    )
                    m = relative_error(frame.image, ref)
                    est = ev.estimate(req, frame)
                    e = est["image_relative_error"]
                    g = est["per_transfer"][0].get("shading_gain", float("nan"))
                    state = "settled" if settled else "dragged"
                    cells = [name, tf.describe(), rname, state, ename, f"{100 * m:.3f}", f"{100 * e:.3f}"]
                    print("| " + " | ".join([*cells, f"{e / m:.2f}", f"{g:.2f}"]) + " |", flush=True)
            if not settled:
                r.refine(tf)


if __name__ == "__main__":
    rots = [
        ("anterior", named_view("anterior")),
        ("oblique", view_from_angles(37.0, -23.0)),
        ("oblique2", view_from_angles(-120.0, 40.0)),
    ]
    tfs = [
        TransferFunction.threshold(300.0),
        TransferFunction.threshold(100.0),
        TransferFunction.window(-100.0, 150.0, 40.0),
        TransferFunction.threshold(700.0, soft=20.0),
        TransferFunction.threshold(1000.0),
    ]
    print("| volume | transfer | view | state | effects | measured % | estimated % | est/meas | shading gain |")
    if sys.argv[1] == "phantom":
        from fvr_core.phantom import head_phantom

        run("phantom 96x96x84", head_phantom((96, 96, 84), (2.0, 2.0, 2.5)), tfs, rots, 128)
    else:
        from fvr_core.io import load_volume

        run(
            "CT head /4",
            load_volume("../shared/data/visible_human_female_head_512x512x234_HU.nrrd", downsample=4),
            tfs,
            rots,
            160,
        )
