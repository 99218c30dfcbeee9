"""Fuzz driver for the Python API of ``fvr_core`` (Hypothesis): Volume, TransferFunction, FourierRenderer, render.

Each case draws a volume array (dtype, byte order, shape, values from tiny to huge, NaN/Inf, constant), its
spacing, direction and origin, a transfer function, a floor, the renderer's settings, a rotation, an image size,
a pixel size and a centre, some valid and some not, and runs ``Volume(...)``, ``FourierRenderer(...)``,
``render(...)``, ``refine(...)``, ``error_estimate(...)`` and ``kept_fraction(...)``. Acceptable outcomes:

- a result that keeps its promises: a finite float32 image of the geometry's shape, finite or NaN estimates
  (NaN only when nothing is kept), a kept fraction in [0, 1];
- a ValueError or TypeError (or NotEnoughMemoryError) raised by fvr_core's own code, whose one-line message
  names the argument or the data at fault, and none of the internals of numba or numpy.

Anything else (another exception, an error raised inside numba/numpy, a message that leaks their internals,
a warning raised from fvr_core, a non-finite image) is a bug and the case is printed. On smooth volumes (sums of
Gaussians well inside the grid) the refined image is also compared with their closed-form projection
(``fvr_core.reference.gaussian_blobs_projection``) on the same pixel grid; the worst relative error is printed.

Usage::

    python benchmarks/fuzz_api.py --minutes 10

``tests/fvr_core/test_fuzz_api.py`` runs a short bounded version under pytest.
"""

from __future__ import annotations

import argparse
import faulthandler
import math
import sys
import tempfile
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from fvr_core import FourierRenderer, NotEnoughMemoryError, TransferFunction, Volume, named_view  # noqa: E402
from fvr_core.reference import gaussian_blobs, gaussian_blobs_projection, relative_error  # noqa: E402

FVR_DIR = str(ROOT / "fvr_core")
#: words a refusal's message may use to name what is at fault (per step); one of them must appear
NAMES = {
    "volume": ("volume", "spacing", "direction", "origin", "values", "dtype", "voxel", "3-D"),
    "transfer": ("mode", "threshold", "hi", "lo", "window", "soft", "edge"),
    "renderer": (
        "volume",
        "floor",
        "n_spectra",
        "image_size",
        "basis",
        "values",
        "memory",
        "constant",
        "NaN",
        "spectra",
        "pixels",
        "image",
    ),
    "render": ("rotation", "transfer", "quality", "image_size", "pixel_size", "centre", "pixels", "image", "view"),
}
#: phrases of numpy's, numba's and Python's own messages: a refusal that contains one leaks internals
INTERNAL = (
    "numba",
    "llvm",
    "Traceback",
    "ufunc",
    "unsupported operand",
    "object of type",
    "could not convert",
    "only integer scalar",
    "index out of bounds",
    "NoneType",
    "has no attribute",
    "not subscriptable",
    "cannot reshape",
    "setting an array element",
    "truth value of an array",
    "invalid literal",
    "got an unexpected keyword",
    "positional argument",
)
#: the tolerance of the refined image against the closed-form projection of smooth volumes (slice interpolation
#: and int16 spectra: 2e-5 to 3e-5 measured on blobs of sigma 1.6-2 voxels)
SMOOTH_TOLERANCE = 1e-3


class ApiBug(Exception):
    """An outcome the API must never have."""


@dataclass
class Case:
    data: Any
    spacing: Any
    direction: Any
    origin: Any
    transfer: dict
    floor: Any
    n_spectra: Any
    image_size: Any
    rotation: Any
    quality: Any
    render_size: Any
    pixel_size: Any
    centre: Any
    blobs: list | None  # smooth volumes: the Gaussians (amplitude, centre index, sigma voxels) they sample

    @property
    def smooth(self) -> bool:
        return self.blobs is not None

    def describe(self) -> str:
        d = self.data
        if isinstance(d, np.ndarray):
            what = f"array {d.shape} {d.dtype}"
            if d.size and d.dtype.kind in "iuf":
                with np.errstate(all="ignore"):
                    what += f" values {np.nanmin(d)!r}..{np.nanmax(d)!r}"
        else:
            what = repr(d)[:80]
        direction = self.direction.tolist() if isinstance(self.direction, np.ndarray) else self.direction
        rotation = self.rotation.round(4).tolist() if isinstance(self.rotation, np.ndarray) else self.rotation
        return (
            f"data={what} spacing={self.spacing!r} direction={direction!r} "
            f"origin={self.origin!r} transfer={self.transfer!r} floor={self.floor!r} n_spectra={self.n_spectra!r} "
            f"image_size={self.image_size!r} rotation={rotation!r} "
            f"quality={self.quality!r} render_size={self.render_size!r} pixel_size={self.pixel_size!r} "
            f"centre={self.centre!r} smooth={self.smooth}"
        )


# --------------------------------------------------------------------------------------------- strategies
NUMBERS = st.one_of(
    st.floats(-1e3, 1e3, allow_nan=False),
    st.sampled_from([0.0, -0.0, 1.0, -1.0, 1e-300, 1e-30, 1e29, 1e30, -1e36, 1e38, math.inf, -math.inf, math.nan]),
    st.floats(allow_nan=True, allow_infinity=True),
)
POSITIVE = st.one_of(
    st.floats(0.05, 20.0), st.sampled_from([1.0, 0.5, 2.5]), st.sampled_from([0.0, -1.0, 1e-9, 1e7, math.nan, math.inf])
)

DTYPES = [
    "uint8",
    "int8",
    "uint16",
    "int16",
    ">i2",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "float16",
    "float32",
    ">f4",
    "float64",
    "bool",
    "complex64",
    "object",
    "U3",
]


def rotations(valid: bool) -> st.SearchStrategy:
    def rot(q: tuple[float, float, float, float]) -> np.ndarray:
        w, x, y, z = np.asarray(q) / max(np.linalg.norm(q), 1e-12)
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )

    if valid:
        unit = st.floats(-1, 1, allow_nan=False)
        return st.one_of(
            st.tuples(unit, unit, unit, unit).filter(lambda q: sum(v * v for v in q) > 1e-2).map(rot),
            st.sampled_from(["anterior", "left", "superior", "posterior"]).map(named_view),
        )
    return st.one_of(
        st.just(np.diag([1.0, 1.0, -1.0])),
        st.just(np.full((3, 3), np.nan)),
        st.just(np.eye(2)),
        st.just(2 * np.eye(3)),
        st.just("left"),
        st.just(None),
        st.lists(NUMBERS, min_size=9, max_size=9),
    )


@st.composite
def volume_arrays(draw, bad: bool = False) -> tuple[Any, list | None]:
    if bad:  # not a 3-D array of numbers at all
        return draw(
            st.one_of(
                st.just(None),
                st.just([[1, 2], [3, 4]]),
                st.just(np.zeros((4, 4))),
                st.just(np.zeros((2, 3, 4, 5))),
                st.just(np.zeros((1, 5, 5))),
                st.just("vol"),
                st.just(np.zeros((0, 4, 4))),
            )
        ), None
    if draw(st.booleans()):  # smooth: Gaussians well inside the grid, with a closed-form projection
        shape = tuple(draw(st.integers(18, 26)) for _ in range(3))
        blobs = []
        for _ in range(draw(st.integers(1, 3))):
            centre = tuple(draw(st.floats(0.42, 0.58)) * (n - 1) for n in shape)
            blobs.append((draw(st.floats(0.2, 1.0)), centre, draw(st.floats(1.5, 2.0))))  # sigma in voxels
        scale = draw(st.sampled_from([1.0, 1000.0, 1e-6, 1e20]))
        blobs = [(scale * a, c, s) for a, c, s in blobs]
        dtype = draw(st.sampled_from(["float32", "float64"]))
        return gaussian_blobs(shape, blobs).astype(dtype), blobs
    shape = tuple(draw(st.integers(2, 14)) for _ in range(3))
    dtype = np.dtype(draw(st.sampled_from(DTYPES)))  # bool, complex, object and text are refused or converted
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    kind = draw(st.sampled_from(["noise", "constant", "two", "blocks", "extreme"]))
    if dtype.kind in "OU":
        return np.zeros(shape, dtype=dtype), None
    if dtype.kind == "b":
        return rng.random(shape) > 0.7, None
    info = np.iinfo(dtype) if dtype.kind in "iu" else None
    if kind == "constant":
        arr = np.full(shape, 3, dtype=dtype)
    elif kind == "two":
        arr = np.where(rng.random(shape) > 0.5, 5, 6).astype(dtype)
    elif kind == "blocks":
        arr = np.zeros(shape, dtype=dtype)
        arr[tuple(slice(n // 4, n - n // 4) for n in shape)] = 100
    elif kind == "extreme":
        if info is not None:
            arr = rng.integers(
                info.min, info.max, size=shape, dtype=np.int64 if dtype.kind == "i" else np.uint64, endpoint=True
            ).astype(dtype)
        else:
            mag = draw(st.sampled_from([1e-300, 1e-40, 1e-20, 1e20, 1e29, 1e35, 3e38]))
            with np.errstate(over="ignore"):  # 3e38 in float16: Inf, which the API must refuse
                arr = (rng.random(shape) * mag).astype(dtype)
            if draw(st.booleans()):
                arr.flat[draw(st.integers(0, arr.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    else:
        hi = 4000 if info is None else min(info.max, 4000)
        lo = -1024 if info is None else max(info.min, -1024)
        arr = rng.integers(lo, hi, size=shape, endpoint=True).astype(dtype)
    if draw(st.booleans()):  # a non-contiguous view
        arr = np.asfortranarray(arr) if draw(st.booleans()) else np.swapaxes(arr, 0, 2)
    return arr, None


#: the arguments a case may get wrong; a case gets at most one wrong (most get none), so most reach render
FIELDS = (
    "data",
    "spacing",
    "direction",
    "origin",
    "mode",
    "lo",
    "hi",
    "soft",
    "floor",
    "n_spectra",
    "image_size",
    "rotation",
    "quality",
    "render_size",
    "pixel_size",
    "centre",
)


@st.composite
def cases(draw) -> Case:
    bad = draw(st.sampled_from([None] * 16 + list(FIELDS)))

    def pick(name: str, valid: st.SearchStrategy, invalid: st.SearchStrategy) -> Any:
        return draw(invalid if bad == name else valid)

    data, blobs = draw(volume_arrays(bad == "data"))
    smooth = blobs is not None
    spacing = pick(
        "spacing",
        st.tuples(st.floats(0.1, 5.0), st.floats(0.1, 5.0), st.floats(0.1, 5.0)),
        st.one_of(st.tuples(POSITIVE, POSITIVE, POSITIVE), st.just((1.0, 2.0)), st.just("1mm")),
    )
    direction = pick(
        "direction",
        st.one_of(st.just(np.eye(3)), rotations(valid=True)),
        st.sampled_from(
            [np.zeros((3, 3)), np.ones((3, 3)), np.full((3, 3), np.nan), "lps", np.eye(4), np.diag([1.0, 1.0, -1.0])]
        ),
    )
    origin = pick(
        "origin",
        st.tuples(st.floats(-500, 500), st.floats(-500, 500), st.floats(-500, 500)),
        st.tuples(NUMBERS, NUMBERS, NUMBERS),
    )
    mode = pick("mode", st.sampled_from(["above", "above", "below", "window"]), st.sampled_from(["sideways", None]))
    lo = pick("lo", st.floats(-1100, 4000), NUMBERS)
    if mode == "window":
        hi = pick(
            "hi",
            st.floats(-1100, 4000).map(lambda h: max(h, lo) if math.isfinite(lo) else h),
            st.one_of(st.none(), NUMBERS),
        )
    else:
        hi = pick("hi", st.none(), NUMBERS)
    soft = pick("soft", st.one_of(st.just(0.0), st.floats(0, 500)), NUMBERS)
    transfer = {"mode": mode, "lo": lo, "hi": hi, "soft": soft}
    if smooth:  # keeps all: a smooth classified volume, well resolved: the oracle applies
        transfer = {"mode": "above", "lo": -1e30, "hi": None, "soft": 0.0}
        base = draw(st.floats(0.3, 3.0))  # mm
        spacing = tuple(base * draw(st.floats(0.8, 1.25)) for _ in range(3))
    floor = pick("floor", st.one_of(st.none(), st.none(), st.floats(-2000, 100)), NUMBERS)
    n_spectra = pick("n_spectra", st.integers(1, 9), st.sampled_from([0, 65, -1, 2.5, "9", None]))
    image_size = pick("image_size", st.integers(8, 64), st.sampled_from([0, 7, -16, 100000, 32.5, "64", [32]]))
    rotation = pick("rotation", rotations(valid=True), rotations(valid=False))
    quality = pick("quality", st.sampled_from(["final", "preview"]), st.sampled_from(["best", None, 1]))
    render_size = pick("render_size", st.one_of(st.none(), st.integers(8, 96)), st.sampled_from([0, 9000, 12.5, "32"]))
    pixel_size = pick(
        "pixel_size",
        st.one_of(st.none(), st.none(), st.floats(0.05, 50.0)),
        st.sampled_from([0.0, -1.0, 1e-9, math.nan, "1", [1.0]]),
    )
    # a valid centre is an offset in mm from the volume's centre (see _run); an invalid one is taken as is
    centre = pick(
        "centre",
        st.one_of(
            st.none(), st.none(), st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-20, 20)).map(np.array)
        ),
        st.sampled_from([(math.nan, 0.0, 0.0), (1e9, 0.0, 0.0), (1.0, 2.0), "here"]),
    )
    if smooth:
        floor, pixel_size, centre, quality = None, None, None, "final"
        n_spectra = n_spectra if isinstance(n_spectra, int) and 1 <= n_spectra <= 9 else 4
        # pixels of at most a voxel (the diagonal over the image): the blobs are well sampled in the image too
        diagonal = float(np.linalg.norm(np.asarray(data.shape) * np.asarray(spacing)))
        image_size = max(32, int(math.ceil(diagonal / min(spacing))))
        render_size = None
    return Case(
        data,
        spacing,
        direction,
        origin,
        transfer,
        floor,
        n_spectra,
        image_size,
        rotation,
        quality,
        render_size,
        pixel_size,
        centre,
        blobs,
    )


# --------------------------------------------------------------------------------------------- running
def _refusal(exc: BaseException, step: str) -> str:
    """The outcome name of an acceptable refusal; raises ApiBug for any other exception."""
    if not isinstance(exc, (ValueError, TypeError, NotEnoughMemoryError)):
        raise ApiBug(f"{step}: {type(exc).__name__}: {exc}\n{traceback.format_exc()}") from exc
    frames = traceback.extract_tb(exc.__traceback__)
    origin = frames[-1].filename if frames else ""
    msg = str(exc)
    if not origin.startswith(FVR_DIR):
        raise ApiBug(
            f"{step}: {type(exc).__name__} raised in {origin}:{frames[-1].lineno if frames else '?'} "
            f"(not by fvr_core): {msg}"
        ) from exc
    if not msg.strip() or "\n" in msg.strip():
        raise ApiBug(f"{step}: {type(exc).__name__} with an empty or multi-line message: {msg!r}") from exc
    leaked = [p for p in INTERNAL if p.lower() in msg.lower()]
    if leaked:
        raise ApiBug(f"{step}: message leaks internals ({leaked[0]!r}): {msg}") from exc
    if not any(word.lower() in msg.lower() for word in NAMES[step]):
        raise ApiBug(f"{step}: message names no argument ({', '.join(NAMES[step])}): {msg}") from exc
    return f"{step}: {type(exc).__name__}"


WORST_SMOOTH = [0.0]


LAST_CASE: Path | None = None  # when set, each case is described there before it runs (to find native crashes)


def run_case(case: Case) -> str:
    """Run one case through the API; returns the outcome ('image' or the refusal), raises ApiBug."""
    if LAST_CASE is not None:
        with open(LAST_CASE, "w") as f:
            f.write(case.describe() + "\n")
        if isinstance(case.data, np.ndarray):
            np.save(LAST_CASE.with_suffix(".npy"), case.data, allow_pickle=True)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        outcome = _run(case)
    for w in rec:
        if str(w.filename).startswith(FVR_DIR):
            raise ApiBug(f"warning from fvr_core: {w.category.__name__}: {w.message} ({w.filename}:{w.lineno})")
    return outcome


def _run(case: Case) -> str:
    try:
        volume = Volume(case.data, spacing=case.spacing, direction=case.direction, origin=case.origin)
    except BaseException as exc:
        return _refusal(exc, "volume")
    try:
        tf = TransferFunction(**case.transfer)
    except BaseException as exc:
        return _refusal(exc, "transfer")
    try:
        renderer = FourierRenderer(
            volume,
            n_spectra=case.n_spectra,
            floor=case.floor,
            image_size=case.image_size,
            cache=None,
            max_bytes=1 << 30,
        )
    except BaseException as exc:
        return _refusal(exc, "renderer")
    centre = volume.center + case.centre if isinstance(case.centre, np.ndarray) else case.centre
    try:
        frame = renderer.render(case.rotation, tf, case.quality, case.render_size, case.pixel_size, centre)
        kept = renderer.kept_fraction(tf)
        errors = renderer.error_estimate(case.rotation, tf, frame)  # the readout of that image
        renderer.refine(tf)
        exact = renderer.render(case.rotation, tf, case.quality, case.render_size, case.pixel_size, centre)
    except BaseException as exc:
        return _refusal(exc, "render")
    for f in (frame, exact):
        image = f.image
        if image.dtype != np.float32 or image.shape != tuple(f.geometry.shape) or not np.isfinite(image).all():
            raise ApiBug(
                f"bad image: {image.dtype} {image.shape} vs geometry {f.geometry.shape}, finite "
                f"{bool(np.isfinite(image).all())}"
            )
    if not 0.0 <= kept <= 1.0:
        raise ApiBug(f"kept fraction {kept} outside [0, 1]")
    for k, v in errors.items():
        if isinstance(v, float) and not math.isfinite(v) and not (math.isnan(v) and kept == 0.0):
            raise ApiBug(f"error estimate {k} = {v} although {kept:.3g} of the mass is kept")
    if case.smooth:
        reference = gaussian_blobs_projection(volume, case.blobs, exact.geometry)
        err = relative_error(exact.image, reference)
        WORST_SMOOTH[0] = max(WORST_SMOOTH[0], err)
        if not err <= SMOOTH_TOLERANCE:
            raise ApiBug(
                f"refined image differs from the exact projection by {100 * err:.2f} % "
                f"(tolerance {100 * SMOOTH_TOLERANCE:g} %)"
            )
        return "image (checked against the reference)"
    return "image"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=1.0, help="how long to fuzz (default 1)")
    ap.add_argument("--batch", type=int, default=100, help="examples per Hypothesis run")
    ap.add_argument("--seed", type=int, default=None, help="Hypothesis seed (default: random)")
    ap.add_argument(
        "--last-case",
        default=str(Path(tempfile.gettempdir()) / "fvr_fuzz_api_last_case.txt"),
        help="file that always describes the case being run (its array beside it, .npy), to find native crashes",
    )
    args = ap.parse_args(argv)
    global LAST_CASE
    LAST_CASE = Path(args.last_case) if args.last_case else None
    faulthandler.enable()
    deadline = time.monotonic() + 60 * args.minutes
    counts: dict[str, int] = {}
    bugs: list[str] = []
    seen: set[str] = set()
    tried = 0

    @settings(
        max_examples=args.batch,
        deadline=None,
        database=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(case=cases())
    def one(case: Case) -> None:
        nonlocal tried
        if time.monotonic() > deadline:
            return
        tried += 1
        try:
            outcome = run_case(case)
        except ApiBug as bug:
            outcome = "BUG"
            key = str(bug).splitlines()[0][:100]
            if key not in seen:
                seen.add(key)
                text = f"--- BUG #{len(bugs) + 1}: {bug}\n    case: {case.describe()}"
                bugs.append(text)
                print(text, flush=True)
        counts[outcome] = counts.get(outcome, 0) + 1

    t0 = time.monotonic()
    runs = 0
    while time.monotonic() < deadline:
        if args.seed is not None:
            one = settings(derandomize=False)(one)
        one()
        runs += 1
    print(f"fuzz_api: {tried} inputs in {time.monotonic() - t0:.0f} s ({runs} Hypothesis runs), {len(bugs)} bug(s)")
    for k in sorted(counts, key=lambda k: -counts[k]):
        print(f"  {counts[k]:6d}  {k}")
    print(
        f"  worst refined-vs-exact error on smooth volumes: {100 * WORST_SMOOTH[0]:.2f} % "
        f"(tolerance {100 * SMOOTH_TOLERANCE:g} %)"
    )
    return 1 if bugs else 0


if __name__ == "__main__":
    sys.exit(main())
