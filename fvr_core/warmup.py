"""Compile the engine's numba kernels before their first real use: ``python -m fvr_core.warmup``.

Every kernel is compiled with ``cache=True``: the first process that calls it compiles it (seconds each, over a
minute in all on a busy 2-core machine) and writes the machine code next to the module, and every later
process loads it in milliseconds. Compiling holds the interpreter lock, so a first depth-cued frame or a first
exact-edge frame compiled in the viewer's render thread would freeze its window for as long. The installer
(``.ci/install``) runs this once, so the viewer and the tests start with every kernel compiled.

It renders a small CT-like phantom (:func:`fvr_core.phantom.head_phantom`, integer HU), a float copy of it,
a copy with float32 spectra, and x-fastest (Fortran-ordered) int16 and uint8 copies, as NRRD and NIfTI files
load, through every path: the build, new views and threshold changes with exact edges, ringing suppression, a
refined frame, depth cueing, shading and colour classes.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

import numpy as np

__all__ = ["load_runtime", "warm_kernels"]


def load_runtime() -> None:
    """Load numba's runtime and parallel threading layer now (one tiny cached kernel, no compiling): what the
    first kernel call would import otherwise, for a caller that wants those modules in place early (the viewer,
    before it freezes its start-up objects out of the garbage collector's young generations)."""
    from . import _kernels

    _kernels.add_scratch(np.zeros((1, 1, 1), np.float32), np.zeros((1, 1), np.float32))


def warm_kernels(report: Callable[[str], None] | None = None) -> float:
    """Run every compiled path of the engine once on small volumes; returns the seconds it took.

    ``report(message)`` is told as each part starts.
    """
    from . import FourierRenderer, TransferFunction, view_from_angles
    from .classes import parse_class
    from .effects import Effects, EffectsRequest, EffectsView
    from .phantom import head_phantom

    say = report or (lambda message: None)
    t0 = time.perf_counter()
    head = head_phantom(shape=(28, 28, 24), spacing=(6.0, 6.0, 7.0), noise=8.0)
    as_float = head.replace(data=head.data.astype(np.float32) + np.float32(0.25))
    # numba compiles each kernel per dtype and memory layout: NRRD and NIfTI files load x-fastest (Fortran order;
    # the head CT as int16, bonsai and engine as uint8), DICOM series and raw files in C order
    x_fastest = head.replace(data=np.asfortranarray(head.data))
    as_uint8 = head.replace(data=np.asfortranarray(np.clip(head.data // 16 + 64, 0, 255).astype(np.uint8)), units="")
    rot = view_from_angles(30.0, 20.0)
    tf = TransferFunction.threshold(300.0)
    volumes = (
        ("integer", head, "int16"),
        ("float", as_float, "int16"),
        ("float32", head, "float32"),
        ("x-fastest integer", x_fastest, "int16"),
        ("x-fastest uint8", as_uint8, "int16"),
    )
    for name, vol, storage in volumes:
        say(f"{name} volume ({storage} spectra): building its spectra")
        r = FourierRenderer(vol, image_size=24, storage=storage)
        say(f"{name} volume: views and threshold changes")
        for quality, antialias in (("final", False), ("preview", True)):
            for tau in (300.0, 120.0, 700.0):  # a new view, then two changes at the same view (packed images)
                r.render(rot, TransferFunction.threshold(tau), quality=quality, antialias=antialias)
        r.render(rot, TransferFunction.window(0.0, 400.0, soft=20.0))
        r.error_estimate(rot, tf)
        say(f"{name} volume: refinement")
        r.refine(tf)
        r.render(view_from_angles(-40.0, 10.0), tf, antialias=True)
        say(f"{name} volume: depth cue, shading and colour classes")
        view = EffectsView(r)
        bone, skin = parse_class("200:3000:white"), parse_class("-100:150:red")
        for effects in (Effects(depth=0.7), Effects(relief_px=2.0), Effects(classes=(bone, skin), depth=0.5)):
            for quality in ("preview", "final"):
                view.render(EffectsRequest(rot, tf, quality=quality, effects=effects))
            view.render(EffectsRequest(rot, tf, effects=effects), settle=lambda: False)
        moved = Effects(classes=(parse_class("250:3000:white"), skin))  # one class changed at the same view
        for effects in (Effects(classes=(bone, skin)), moved):
            view.render(EffectsRequest(rot, tf, effects=effects))
    return time.perf_counter() - t0


def main() -> int:
    took = warm_kernels(lambda message: print(f"  {message}", flush=True))
    print(f"compiled the engine's kernels in {took:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
