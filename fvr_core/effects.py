"""Beyond one threshold at one view: colour classes, depth cueing and shading composed into one frame (no Qt).

The viewer's frames with effects come from here, so that the viewer and ``fvr render`` mean the same thing by
each effect: the colour classes are :class:`~fvr_core.classes.ClassView` (a changed class at a fixed view is one
weighted sum), depth cueing is :func:`~fvr_core.depth.depth_cued_frame` (one gather pass per transfer function),
shading is :func:`~fvr_core.shading.shade` of each class image (a derivative of the frame), and the RGB image is
:func:`~fvr_core.classes.compose`. :class:`EffectsView` keeps the class images of the last view, so a class
dragged at a fixed view is a reweight and a new view slices once.

An :class:`EffectsFrame` is a :class:`~fvr_core.renderer.Frame` whose ``image`` is what a grey window is fitted
to: the brightest channel of the RGB image for classes (so that one window keeps the colours' ratios), the
depth-cued and/or shaded line integrals otherwise. ``planes`` are the class images (one per class, before
colour), ``rgb`` the composition or None.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .antialias import suppress_ringing
from .classes import MAX_CLASSES, ClassView, ColourClass, compose
from .depth import DEPTH_RESIDUAL, check_strength, depth_cued_frame, depth_range, ramp
from .estimate import footprint_gap, shading_gain
from .renderer import SLICE_RESIDUAL, FourierRenderer, Frame, ImageGeometry, PreprocessCancelled, RenderRequest, View
from .shading import light_direction, shade
from .transfer import TransferFunction

__all__ = ["Effects", "EffectsFrame", "EffectsRequest", "EffectsView", "coverage_note", "effects_line"]


#: the light's default direction in the image plane (degrees from the image's right towards its down: upper left)
DEFAULT_LIGHT_DEG = 315.0


@dataclass(frozen=True)
class Effects:
    """What is drawn beyond one grey transfer function.

    classes : tuple of ColourClass, or empty
        Up to :data:`~fvr_core.classes.MAX_CLASSES` colour classes (empty: the grey transfer function).
    depth : float
        Depth-cue strength in [0, 1] (0: none): weight 1 at the object's nearest point, 1 - depth at its farthest.
    relief_px : float
        Shading: the image plus ``relief_px`` pixel sizes times its derivative towards the light (0: none).
    light_deg : float
        The light's direction in the image plane, degrees from the image's right towards its down.
    """

    classes: tuple[ColourClass, ...] = ()
    depth: float = 0.0
    relief_px: float = 0.0
    light_deg: float = DEFAULT_LIGHT_DEG

    def __post_init__(self) -> None:
        classes = tuple(self.classes)
        if len(classes) > MAX_CLASSES:
            raise ValueError(f"at most {MAX_CLASSES} colour classes, got {len(classes)}")
        for c in classes:
            if not isinstance(c, ColourClass):
                raise TypeError(f"classes must be ColourClass objects, got {type(c).__name__}")
        object.__setattr__(self, "classes", classes)
        object.__setattr__(self, "depth", check_strength(self.depth))
        if not (math.isfinite(self.relief_px) and 0.0 <= self.relief_px <= 50.0):
            raise ValueError(f"the shading relief must be 0 to 50 pixel sizes, got {self.relief_px!r}")
        light_direction(self.light_deg)  # finite

    @property
    def active(self) -> bool:
        """Whether anything beyond the plain grey X-ray is asked for."""
        return bool(self.classes) or self.depth > 0.0 or self.relief_px > 0.0

    def to_dict(self, pixel_size: float | None = None, keep_light: bool = False) -> dict:
        """JSON-able: the classes, ``depth_cue`` (if on) and ``shading`` (if on; ``relief_mm`` too with
        ``pixel_size``), as the sidecars of ``fvr render`` and the viewer's colour export write them; read back
        by :meth:`from_dict`. ``keep_light``: also ``light_angle_deg`` while shading is off (a remembered state:
        the light slider keeps its place)."""
        out: dict = {"classes": [c.to_dict() for c in self.classes]}
        if keep_light and self.relief_px <= 0:
            out["light_angle_deg"] = self.light_deg
        if self.depth > 0:
            out["depth_cue"] = {"strength": self.depth}
        if self.relief_px > 0:
            out["shading"] = {"light_angle_deg": self.light_deg, "relief_px": self.relief_px}
            if pixel_size is not None:
                out["shading"]["relief_mm"] = self.relief_px * pixel_size
        return out

    @classmethod
    def from_dict(cls, d: object) -> Effects:
        """The Effects of a :meth:`to_dict` (a sidecar's or a remembered one): ``ValueError`` naming the part
        that is not one (the caller falls back to ``Effects()``)."""
        if not isinstance(d, dict):
            raise ValueError(f"effects must be a JSON object, got {type(d).__name__}")
        try:
            classes = tuple(ColourClass.from_dict(c) for c in d.get("classes") or ())
            depth = float((d.get("depth_cue") or {}).get("strength", 0.0))
            shading: dict = d.get("shading") or {}
            relief = float(shading.get("relief_px", 0.0))
            light = shading.get("light_angle_deg", d.get("light_angle_deg"))
            light = DEFAULT_LIGHT_DEG if light is None else float(light)
            return cls(classes, depth, relief, light)
        except (KeyError, TypeError, AttributeError, ValueError) as exc:
            raise ValueError(f"not a valid effects record ({type(exc).__name__}: {exc})") from None


@dataclass(frozen=True)
class EffectsRequest(RenderRequest):
    """A :class:`~fvr_core.renderer.RenderRequest` with effects (``transfer`` is the grey one, used when
    ``effects.classes`` is empty)."""

    effects: Effects = field(default_factory=Effects)


@dataclass(frozen=True, eq=False)
class EffectsFrame(Frame):
    """A Frame with effects (see the module docstring). ``exact``: every transfer function in it was refined
    when it was rendered (exact to the slice interpolation); ``refined_after``: the renderer's refined transfer
    function once the frame was made (the renderer holds one at a time)."""

    effects: Effects = field(default_factory=Effects)
    planes: np.ndarray | None = None
    rgb: np.ndarray | None = None
    exact: bool = False
    class_exact: tuple[bool, ...] = ()
    refined_after: TransferFunction | None = None
    #: per plane of a final frame, the ringing and resolution of its (shaded) image
    #: (:func:`~fvr_core.estimate.footprint_gap`, as a plain frame's ``footprint_gap``); empty for previews
    footprint_gaps: tuple[float, ...] = ()


def coverage_note(effects: Effects) -> str:
    """What the accuracy readout covers for these effects, in one honest sentence ('' for none)."""
    if not effects.active:
        return ""
    text = "Estimated: truncation to the basis and slice interpolation"
    if effects.classes:
        text += " for each class (the Controls panel shows the worst)"
    extras = []
    if effects.depth > 0:
        extras.append(
            "the depth cue's ramp at each voxel (dragged: the basis without exact edges; settled: the depth-cued "
            f"slice's {100 * DEPTH_RESIDUAL:.1f} % residual)"
        )
    if effects.relief_px > 0:
        extras.append("shading's derivative of the error")
    if extras:
        text += ", with " + " and ".join(extras)
    return text + "; and the pixels' ringing and resolution (final frames)."


def effects_line(frame: EffectsFrame) -> str:
    """One line naming what an effects frame shows and whether it is exact (the viewer's info line)."""
    eff = frame.effects
    parts = []
    if eff.classes:
        parts.append(f"{len(eff.classes)} colour classes")
    else:
        parts.append(frame.transfer.describe())
    if eff.depth > 0:
        parts.append(f"depth cue {eff.depth:.2f}")
    if eff.relief_px > 0:
        parts.append(f"shading {eff.relief_px:g} px at {eff.light_deg:.0f}°")
    parts.append("exact (refined)" if frame.exact else "from the basis")
    return " · ".join(parts)


class EffectsView:
    """Renders :class:`EffectsRequest` s on one renderer, keeping the last view's class images."""

    def __init__(self, renderer: FourierRenderer) -> None:
        self.renderer = renderer
        self._classes: ClassView | None = None

    def _class_view(self, request: EffectsRequest) -> ClassView:
        r = self.renderer
        classes = list(request.effects.classes)
        key = r.view(request.rotation, request.quality, request.image_size).key
        held = self._classes
        if held is not None and held.view.key == key and len(held.classes) == len(classes):
            for i, c in enumerate(classes):
                if held.classes[i] != c:
                    held.set_class(i, c)
            return held
        self._classes = ClassView(r, request.rotation, classes, request.quality, request.image_size)
        return self._classes

    def render(
        self,
        request: EffectsRequest,
        settle: Callable[[], bool] | None = None,
        geometry: ImageGeometry | None = None,
        progress: Callable[[float, str], None] | None = None,
    ) -> EffectsFrame:
        """The frame of ``request``. With ``settle`` (a cancel callback polled by the refinements) every
        transfer function in it is refined first, so the frame is exact (:class:`PreprocessCancelled` when
        cancelled). ``geometry``: render on this image geometry (e.g. an export's region, any shape) instead of
        the request's view; such a frame does not replace the class images kept for the request's view.
        ``progress(fraction, message)`` is told as each transfer function is settled."""
        t0 = time.perf_counter()
        r, eff = self.renderer, request.effects
        report = progress or (lambda f, m: None)
        transfers = self._transfers(request)
        n = len(transfers)
        if eff.depth > 0:
            images, exact = [], []
            frame = None
            for i, tf in enumerate(transfers):
                if settle is not None and r.refined_transfer != tf:
                    report(i / n, f"settling {i + 1} of {n}")
                    r.refine(tf, cancel=settle)
                frame = self._plane(request, tf, geometry)
                images.append(frame.image)
                exact.append(r.refined_transfer == tf)
            assert frame is not None
            geo: ImageGeometry = frame.geometry
            gamma = frame.coefficients
        elif eff.classes:
            if geometry is None:
                cv = self._class_view(request)
            else:
                cv = ClassView(r, request.rotation, list(eff.classes), request.quality, geometry=geometry)
            if settle is not None:
                cv.settle(progress=report, cancel=settle)
            images, exact, geo = list(cv.images), list(cv.exact), cv.geometry
            gamma = r.coefficients(transfers[0])
        else:
            if settle is not None and r.refined_transfer != request.transfer:
                report(0.0, "settling")
                r.refine(request.transfer, cancel=settle)
            plain = self._plane(request, request.transfer, geometry)
            images, exact, geo, gamma = (
                [plain.image],
                [r.refined_transfer == request.transfer],
                plain.geometry,
                plain.coefficients,
            )
        return self._finish(request, images, exact, geo, gamma, t0)

    def render_many(
        self,
        request: EffectsRequest,
        geometries: Sequence[ImageGeometry],
        settle: bool = True,
        cancel: Callable[[], bool] | None = None,
        progress: Callable[[float, str], None] | None = None,
    ) -> list[EffectsFrame]:
        """The frames of ``request`` on each of ``geometries`` (a turntable's views), each what :meth:`render`
        gives on that geometry. Transfer function by transfer function: with ``settle`` each is refined once
        for all the geometries (the renderer holds one refined spectrum at a time, so frame by frame would
        refine every class again for every frame), then its image rendered on each. ``cancel`` is polled by
        the refinements and before each image (:class:`PreprocessCancelled`); ``progress(fraction, message)``
        is told after each image. The class images of the screen's view are not replaced."""
        t0 = time.perf_counter()
        r = self.renderer
        stop = cancel or (lambda: False)
        report = progress or (lambda f, m: None)
        transfers = self._transfers(request)
        n, m = len(transfers), len(geometries)
        planes: list[list[tuple[Frame, bool]]] = [[] for _ in geometries]
        for i, tf in enumerate(transfers):
            if settle and r.refined_transfer != tf:
                report(i / n, f"settling {i + 1} of {n}")
                r.refine(tf, cancel=stop)
            for k, geo in enumerate(geometries):
                if stop():
                    raise PreprocessCancelled("cancelled")
                planes[k].append((self._plane(request, tf, geo), r.refined_transfer == tf))
                report((i * m + k + 1) / (n * m), f"frame {k + 1} of {m}" + (f", {i + 1} of {n}" if n > 1 else ""))
        out = []
        for held in planes:
            first = held[0][0]
            images, exact = [f.image for f, _ in held], [e for _, e in held]
            out.append(self._finish(request, images, exact, first.geometry, first.coefficients, t0))
        return out

    @staticmethod
    def _transfers(request: EffectsRequest) -> list[TransferFunction]:
        return [c.transfer for c in request.effects.classes] or [request.transfer]

    def _plane(self, request: EffectsRequest, transfer: TransferFunction, geometry: ImageGeometry | None) -> Frame:
        """The image of one transfer function (exact when it is the renderer's refined one): depth-cued with the
        request's depth cue, else the plain frame (with the renderer's exact edges while not refined); on
        ``geometry``, else the request's view."""
        r, eff = self.renderer, request.effects
        if eff.depth > 0:  # one ramp for every class: over the depth of what any of them keeps
            geo = geometry or r.geometry(request.rotation, request.quality, request.image_size)
            weights = ramp(eff.depth, *depth_range(r, geo, self._transfers(request)))
            size = request.image_size
            return depth_cued_frame(
                r, request.rotation, transfer, eff.depth, request.quality, size, weights=weights, geometry=geo
            )
        if geometry is None:
            return r.view(request.rotation, request.quality, request.image_size).render(transfer)
        return View(r, geometry, request.quality).render(transfer)

    def _finish(
        self,
        request: EffectsRequest,
        images: list[np.ndarray],
        exact: list[bool],
        geo: ImageGeometry,
        gamma: np.ndarray,
        t0: float,
    ) -> EffectsFrame:
        """The EffectsFrame of the transfer functions' images: ringing suppressed (if asked), shaded, composed."""
        r, eff = self.renderer, request.effects
        ratio = r.voxels_per_pixel(geo)

        def shaded(im: np.ndarray) -> np.ndarray:
            if eff.relief_px <= 0:
                return im
            return shade(im, geo.pixel_size, eff.light_deg, eff.relief_px * geo.pixel_size)

        raw = [shaded(im) for im in images]  # without the ringing filter: what the readout's gap compares
        shown = [shaded(suppress_ringing(im, ratio)) for im in images] if request.antialias else raw
        gaps: tuple[float, ...] = ()
        if request.quality == "final":  # the readout's ringing-and-resolution part, as a plain frame's
            gaps = tuple(
                footprint_gap(im, ratio, filtered=bool(request.antialias), shown=sh) for im, sh in zip(raw, shown)
            )
        images = shown
        planes = np.stack(images).astype(np.float32, copy=False)
        rgb = compose(images, eff.classes) if eff.classes else None
        image = np.ascontiguousarray(rgb.max(axis=2) if rgb is not None else planes[0])
        timings = {"total_ms": 1e3 * (time.perf_counter() - t0)}
        return EffectsFrame(
            image,
            geo,
            request.transfer,
            request.quality,
            np.asarray(gamma),
            timings,
            request.id,
            True,
            bool(request.antialias),
            effects=eff,
            planes=planes,
            rgb=rgb,
            exact=all(exact),
            class_exact=tuple(bool(e) for e in exact),
            refined_after=r.refined_transfer,
            footprint_gaps=gaps,
        )

    def estimate(self, request: EffectsRequest, frame: EffectsFrame | None = None) -> dict:
        """The accuracy readout of an effects frame: per transfer function its estimated relative error
        (truncation to the basis, slice interpolation and, with a final ``frame``, its pixels' ringing and
        resolution, ``frame.footprint_gaps``: root sum of squares), the worst as ``image_relative_error``, and
        ``covers`` (:func:`coverage_note`).

        * Plain or colour classes: the renderer's estimate (:meth:`FourierRenderer.error_estimate`).
        * Depth cue: the truncation of the depth-weighted volume, each voxel's difference weighted by the ramp
          at its depth (:meth:`ErrorEstimator.estimate` with ``depth_weight``) with the basis's own weight (a
          dragged depth-cued frame has no exact edges); settled, :data:`~fvr_core.depth.DEPTH_RESIDUAL`.
        * Shading: with the depth cue, the shaded truncation on the estimate's coarse pixels (the basis's
          leakage is smooth: they resolve it); else the truncation (the exact edges' residual, finer than those
          pixels) times :func:`~fvr_core.estimate.shading_gain` of the frame's shaded image of that transfer
          function (``frame``, rendered here when not given). The interpolation residual, a figure above the
          measured, is kept as it is.

        A transfer function that ``frame`` holds exact (``frame.class_exact``: refined when it was rendered,
        though the renderer now holds another) has no truncation: its error is the residual alone."""
        r, eff = self.renderer, request.effects
        named = [(c.name or c.transfer.describe(), c.transfer) for c in eff.classes] or [
            (request.transfer.describe(), request.transfer)
        ]
        if eff.relief_px > 0 and frame is None:
            frame = self.render(request)
        held = frame.class_exact if frame is not None else ()
        geo = frame.geometry if frame is not None else r.geometry(request.rotation, request.quality, request.image_size)
        rotation = geo.rotation
        depth = ramp(eff.depth, *depth_range(r, geo, [tf for _, tf in named])) if eff.depth > 0 else None
        per, errs = [], []
        for i, (name, tf) in enumerate(named):
            e = r.error_estimate(rotation, tf)
            kept = r.kept_fraction(tf) > 0.0
            refined = bool(e["refined"]) or (i < len(held) and held[i] and kept)
            if refined:
                trunc, interp = 0.0, SLICE_RESIDUAL["float32"]
            else:
                trunc, interp = float(e["truncation"]), float(e["interpolation"])
            shading = (eff.relief_px * geo.pixel_size, eff.light_deg) if eff.relief_px > 0 else None
            if depth is not None:
                interp = max(interp, DEPTH_RESIDUAL)
                if not refined and kept:
                    basis = r.basis.effective_weight(r.basis.coefficients(tf))  # no exact edges: the basis alone
                    trunc = r.estimator.estimate(
                        rotation, tf, basis, (), depth_weight=(*depth, geo.centre), shading=shading
                    )
            entry: dict[str, float | str | bool] = {"name": name, "refined": refined, "truncation": trunc}
            if shading is not None and depth is None and frame is not None and frame.planes is not None and not refined:
                gain = shading_gain(frame.planes[i], geo.pixel_size, eff.light_deg, eff.relief_px * geo.pixel_size)
                entry["shading_gain"] = gain
                trunc *= gain
            gaps = frame.footprint_gaps if frame is not None else ()
            res = gaps[i] if i < len(gaps) else 0.0  # where the frame has it (final frames)
            entry["resolution"] = res
            total = math.sqrt(trunc * trunc + interp * interp + res * res) if kept else math.nan
            entry["image_relative_error"] = total
            per.append(entry)
            if math.isfinite(total):
                errs.append(total)
        bound = r.error_estimate(rotation, named[0][1])["paper_bound"]
        return {
            "image_relative_error": max(errs) if errs else math.nan,
            "paper_bound": bound,
            "per_transfer": per,
            "covers": coverage_note(eff),
        }
