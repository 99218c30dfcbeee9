"""Colour classes: up to four transfer functions at one view, each with a colour and a weight, composed
additively into an RGB X-ray (no Qt).

Each class is a :class:`~fvr_core.transfer.TransferFunction` (a window, or above / below a threshold, with a
soft edge), an RGB colour in [0, 1] and a weight. Its image is the renderer's image of its transfer function:
at a view whose M images P_m are kept, one weighted sum Re(sum_m gamma_m P_m) with the class's own
coefficients, so changing one class at a fixed view costs one weighted sum and an update of the RGB image (the
renderer's exact edges, a spatial splat of the voxels near each edge, are added unless ``exact_edges=False``).
The RGB image is sum_c weight_c colour_c image_c (line integrals, value x mm, per channel).

Settled, each class is exact: :meth:`ClassView.settle` refines each class in turn (the spectrum of its exactly
classified volume, one real 3-D FFT) and renders it on the view from that spectrum, exact to the slice
interpolation. The renderer holds one refined spectrum at a time, so the settled class images belong to this
view; a new view renders the classes from the basis again (and settles them again).

Presets for CT in HU (bone, soft tissue, contrast vessels, lung) are in ``resources/class_presets.json``.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _kernels
from .renderer import FourierRenderer, ImageGeometry, View
from .transfer import TransferFunction

__all__ = [
    "MAX_CLASSES",
    "COLOURS",
    "ColourClass",
    "ClassView",
    "PRESETS_PATH",
    "compose",
    "load_presets",
    "parse_class",
    "parse_colour",
]

MAX_CLASSES = 4

#: colour names a class spec may use (or #rrggbb)
COLOURS: dict[str, tuple[float, float, float]] = {
    "white": (1.0, 1.0, 1.0),
    "bone": (1.0, 0.95, 0.8),
    "red": (1.0, 0.15, 0.1),
    "green": (0.2, 0.9, 0.2),
    "blue": (0.2, 0.4, 1.0),
    "yellow": (1.0, 0.9, 0.2),
    "orange": (1.0, 0.55, 0.1),
    "cyan": (0.2, 0.9, 1.0),
    "magenta": (1.0, 0.2, 0.9),
    "pink": (1.0, 0.6, 0.6),
    "skin": (0.95, 0.7, 0.55),
}

PRESETS_PATH = Path(__file__).resolve().parent.parent / "resources" / "class_presets.json"


def parse_colour(text: str) -> tuple[float, float, float]:
    """An RGB colour in [0, 1] from a name of :data:`COLOURS` or ``#rrggbb``; ValueError naming the fix."""
    t = str(text).strip().lower()
    if t in COLOURS:
        return COLOURS[t]
    if re.fullmatch(r"#[0-9a-f]{6}", t):
        return tuple(int(t[i : i + 2], 16) / 255.0 for i in (1, 3, 5))  # type: ignore[return-value]
    raise ValueError(f"unknown colour {text!r}: give #rrggbb or one of {', '.join(COLOURS)}")


@dataclass(frozen=True)
class ColourClass:
    """One class: its transfer function, RGB colour (three numbers in [0, 1]) and weight (>= 0)."""

    transfer: TransferFunction
    colour: tuple[float, float, float]
    weight: float = 1.0
    name: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.transfer, TransferFunction):
            raise TypeError(f"a class needs a TransferFunction, got {type(self.transfer).__name__}")
        c = tuple(float(x) for x in self.colour)
        if len(c) != 3 or not all(math.isfinite(x) and 0.0 <= x <= 1.0 for x in c):
            raise ValueError(f"a class colour must be three numbers in [0, 1] (R, G, B), got {self.colour!r}")
        object.__setattr__(self, "colour", c)
        if not (math.isfinite(self.weight) and self.weight >= 0):
            raise ValueError(f"a class weight must be a finite number >= 0, got {self.weight!r}")
        object.__setattr__(self, "weight", float(self.weight))

    @property
    def rgb_weight(self) -> np.ndarray:
        """weight x colour: what the class's image adds to each channel."""
        return self.weight * np.asarray(self.colour, dtype=np.float64)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "transfer_function": self.transfer.to_dict(),
            "describe": self.transfer.describe(),
            "colour_rgb": list(self.colour),
            "colour_hex": "#" + "".join(f"{round(255 * x):02x}" for x in self.colour),
            "weight": self.weight,
        }

    @classmethod
    def from_dict(cls, d: dict) -> ColourClass:
        tf = d["transfer_function"]
        transfer = TransferFunction(tf["mode"], float(tf["lo"]), tf.get("hi"), float(tf.get("soft", 0.0)))
        colour = parse_colour(d["colour"]) if "colour" in d else tuple(d["colour_rgb"])
        return cls(transfer, colour, float(d.get("weight", 1.0)), str(d.get("name", "")))


def _number(text: str, what: str, spec: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ValueError(f"class {spec!r}: {what} {text!r} is not a number (LO:HI:COLOUR[:WEIGHT])") from None
    if not math.isfinite(x):
        raise ValueError(f"class {spec!r}: {what} must be finite, got {text!r}")
    return x


def parse_class(spec: str, soft: float = 0.0) -> ColourClass:
    """A class from ``LO:HI:COLOUR[:WEIGHT]``: keep LO <= value <= HI; an empty LO keeps values below HI, an
    empty HI values at or above LO. ``soft``: the edge width (data units). ValueError in one line, naming the
    fix, for a bad spec."""
    parts = str(spec).split(":")
    if len(parts) not in (3, 4):
        raise ValueError(f"class {spec!r} must be LO:HI:COLOUR[:WEIGHT] (e.g. 300::white or 100:300:red:0.5)")
    lo_t, hi_t, colour_t = (p.strip() for p in parts[:3])
    if not lo_t and not hi_t:
        raise ValueError(f"class {spec!r} needs LO or HI (or both): e.g. 300::white keeps values >= 300")
    weight = _number(parts[3], "the weight", spec) if len(parts) == 4 else 1.0
    if weight < 0:
        raise ValueError(f"class {spec!r}: the weight must be >= 0, got {weight:g}")
    try:
        colour = parse_colour(colour_t)
    except ValueError as exc:
        raise ValueError(f"class {spec!r}: {exc}") from None
    if lo_t and hi_t:
        lo, hi = _number(lo_t, "LO", spec), _number(hi_t, "HI", spec)
        if hi < lo:
            raise ValueError(f"class {spec!r}: LO {lo:g} > HI {hi:g}; swap them")
        tf = TransferFunction.window(lo, hi, soft)
    elif lo_t:
        tf = TransferFunction.threshold(_number(lo_t, "LO", spec), soft)
    else:
        tf = TransferFunction.below(_number(hi_t, "HI", spec), soft)
    return ColourClass(tf, colour, weight, spec)


def load_presets(path: str | Path | None = None) -> dict[str, list[ColourClass]]:
    """The class presets of a JSON file (default :data:`PRESETS_PATH`): {preset name: [ColourClass, ...]}."""
    p = Path(PRESETS_PATH if path is None else path)
    doc = json.loads(p.read_text())
    out = {}
    for name, entry in doc["presets"].items():
        classes = [ColourClass.from_dict(c) for c in entry["classes"]]
        if not 1 <= len(classes) <= MAX_CLASSES:
            raise ValueError(f"{p}: preset {name!r} has {len(classes)} classes; 1 to {MAX_CLASSES} are allowed")
        out[name] = classes
    return out


def compose(images: Sequence[np.ndarray], classes: Sequence[ColourClass]) -> np.ndarray:
    """(rows, cols, 3) float32: sum over the classes of weight x colour x image."""
    if len(images) != len(classes) or not images:
        raise ValueError(f"compose needs one image per class, got {len(images)} images for {len(classes)} classes")
    out = np.zeros((3, *np.shape(images[0])), np.float32)
    for img, c in zip(images, classes):
        for ch, k in enumerate(c.rgb_weight):
            if k:
                out[ch] += np.float32(k) * img
    return np.moveaxis(out, 0, -1)


class ClassView:
    """The images of up to four colour classes on one view of a renderer, and their RGB composition.

    ``set_class(i, cls)`` renders class i from the view's kept images (a weighted sum with its coefficients)
    and updates the RGB image by its difference (``_kernels.update_planes``); :meth:`settle` makes every class
    exact. ``exact_edges`` (default True): each dragged class also gets the renderer's exact edges (the band
    voxels near its edges splatted in the spatial domain), as a single transfer function does. False: the
    weighted sum alone, a fraction of a millisecond at 256^2, where a window class on a 256^3 volume splats
    2.5-5e5 band voxels (10-20 ms); its images are then those of the basis, smoothed across the bands (on the
    small CT-like test volume windows are 14-21 % off the exact projection that way, 1.5-3.5 % with exact
    edges); the settled images are exact either way. ``geometry`` (an ImageGeometry of any shape) places the
    view instead of ``rotation``, ``image_size`` and ``pixel_size``.
    """

    def __init__(
        self,
        renderer: FourierRenderer,
        rotation: np.ndarray,
        classes: Sequence[ColourClass],
        quality: str = "final",
        image_size: int | None = None,
        pixel_size: float | None = None,
        exact_edges: bool = True,
        geometry: ImageGeometry | None = None,
    ) -> None:
        classes = list(classes)
        if not 1 <= len(classes) <= MAX_CLASSES:
            raise ValueError(f"give 1 to {MAX_CLASSES} colour classes, got {len(classes)}")
        for c in classes:
            if not isinstance(c, ColourClass):
                raise TypeError(f"classes must be ColourClass objects, got {type(c).__name__}")
        self.renderer = renderer
        self.exact_edges = bool(exact_edges)
        if geometry is None:
            self.view = renderer.view(rotation, quality, image_size, pixel_size)
        else:  # any image geometry (an export's region, not square); the renderer checks it when it renders
            self.view = View(renderer, geometry, quality)
        self.classes = classes
        self.images: list[np.ndarray] = []
        self.exact: list[bool] = []
        self.timings: dict = {}
        for c in classes:
            self.images.append(self.view.render(c.transfer, exact_edges=self.exact_edges).image)
            self.exact.append(renderer.refined_transfer == c.transfer)
        self._planes = np.moveaxis(compose(self.images, classes), -1, 0).copy()  # (3, rows, cols)

    @property
    def geometry(self) -> ImageGeometry:
        return self.view.geometry

    @property
    def rgb(self) -> np.ndarray:
        """(rows, cols, 3) float32: the classes composed (a view of the planes; copy to keep)."""
        return np.moveaxis(self._planes, 0, -1)

    def set_class(self, index: int, cls: ColourClass) -> float:
        """Change class ``index`` (one weighted sum at this view); returns the milliseconds it took."""
        if not isinstance(cls, ColourClass):
            raise TypeError(f"a class must be a ColourClass, got {type(cls).__name__}")
        if not 0 <= index < len(self.classes):
            raise IndexError(f"class index {index} is out of range: there are {len(self.classes)} classes")
        t0 = time.perf_counter()
        old, old_k = self.images[index], self.classes[index].rgb_weight
        if cls.transfer == self.classes[index].transfer:
            new = old
        else:
            new = self.view.render(cls.transfer, exact_edges=self.exact_edges).image
        _kernels.update_planes(self._planes, new, old, cls.rgb_weight.astype(np.float32), old_k.astype(np.float32))
        self.images[index] = new
        if new is not old:
            self.exact[index] = self.renderer.refined_transfer == cls.transfer
        self.classes[index] = cls
        ms = 1e3 * (time.perf_counter() - t0)
        self.timings["set_class_ms"] = ms
        return ms

    def settle(
        self, progress: Callable[[float, str], None] | None = None, cancel: Callable[[], bool] | None = None
    ) -> float:
        """Make every class image exact (refine each class, render it from its exact spectrum); returns the
        seconds it took. The renderer is left refined for the last class. ``cancel`` (polled by each
        refinement) stops it with :class:`~fvr_core.PreprocessCancelled`; the classes settled so far stay
        exact and the RGB image stays that of the images held."""
        report = progress or (lambda f, m: None)
        t0 = time.perf_counter()
        n = len(self.classes)
        for i, c in enumerate(self.classes):
            if self.exact[i]:
                continue
            report(i / n, f"settling class {i + 1} of {n}")
            if self.renderer.refined_transfer != c.transfer:
                self.renderer.refine(c.transfer, cancel=cancel)
            image = self.view.render(c.transfer).image
            _kernels.update_planes(
                self._planes, image, self.images[i], c.rgb_weight.astype(np.float32), c.rgb_weight.astype(np.float32)
            )
            self.images[i] = image
            self.exact[i] = True
        self._planes = np.moveaxis(compose(self.images, self.classes), -1, 0).copy()
        report(1.0, "settled")
        s = time.perf_counter() - t0
        self.timings["settle_s"] = s
        return s
