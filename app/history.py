"""History: undo and redo of the transfer function, the view rotation, the grey window, the zoom and pan, the
effects (colour classes, depth cue, shading) and the crop (no Qt).

A step is what is reported as *finished*: a slider or histogram-line release, a typed value, a mode, a preset,
a view key, a roll, the end of a trackball or window drag, a zoom or pan that has come to rest (wheel
notches in a row, a pan drag, the zoom keys, zoom to fit: the canvas's ``framing_change_finished``), and a
finished effects change (a class preset, a class region's release, a depth or shading slider's release: the
EffectsModel's ``changed`` with ``finished``), and a crop once its spectra are installed (undoing it builds, or
takes from the cache, the spectra of the crop before). The
intermediate values of a drag never become steps, so a whole drag or wheel gesture is undone at once. Undoing
sets the model (and the canvas's framing) back through their setters without recording a new step. A newly
opened volume starts a new history; a crop or a rebuild of the volume shown does not.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from psygnal import Signal

from fvr_core import TransferFunction
from fvr_core.effects import Effects

from .model import DisplaySettings, Framing, ViewModel

__all__ = ["History", "Snapshot"]


@dataclass(frozen=True, eq=False)
class Snapshot:
    """The undoable state: the rotation, the transfer function, the grey window (with auto window and invert),
    the framing (None while the history follows no canvas), the effects (``Effects()`` while it follows no
    EffectsModel) and the crop (the world box of the voxel centres kept, LPS mm, as ((lo, hi),) * 3; None: the
    whole volume)."""

    rotation: np.ndarray
    transfer: TransferFunction
    window: tuple[float, float] = (0.0, 1.0)
    auto_window: bool = True
    invert: bool = False
    framing: Framing | None = None
    effects: Effects = Effects()
    crop: tuple[tuple[float, float], ...] | None = None

    def same_crop(self, other: Snapshot) -> bool:
        return _same_crop(self.crop, other.crop)

    def same_view(self, other: Snapshot) -> bool:
        return bool(np.allclose(self.rotation, other.rotation, atol=1e-9))

    def same_display(self, other: Snapshot) -> bool:
        """The same grey window: both fitted to each frame (auto), or the same fixed window; the same invert."""
        if self.auto_window != other.auto_window or self.invert != other.invert:
            return False
        return self.auto_window or bool(np.allclose(self.window, other.window, rtol=1e-9, atol=1e-12))

    def same_framing(self, other: Snapshot) -> bool:
        if self.framing is None or other.framing is None:
            return self.framing is other.framing
        return bool(np.allclose(self.framing, other.framing, rtol=1e-6, atol=1e-6))

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Snapshot)
            and self.transfer == other.transfer
            and self.same_view(other)
            and self.same_display(other)
            and self.same_framing(other)
            and self.effects == other.effects
            and self.same_crop(other)
        )

    __hash__ = None  # type: ignore[assignment]

    def change_to(self, other: Snapshot) -> str:
        """What changes from this state to ``other``, for the Edit menu ('view', 'zoom/pan', 'grey window',
        'transfer function', 'colour classes', 'depth cue', 'shading', or several of them)."""
        parts = [] if self.same_view(other) else ["view"]
        if not self.same_framing(other):
            parts.append("zoom/pan")
        if not self.same_display(other):
            parts.append("grey window")
        if self.transfer != other.transfer:
            parts.append("transfer function")
        a, b = self.effects, other.effects
        if a.classes != b.classes:
            parts.append("colour classes")
        if a.depth != b.depth:
            parts.append("depth cue")
        if (a.relief_px, a.light_deg) != (b.relief_px, b.light_deg):
            parts.append("shading")
        if not self.same_crop(other):
            parts.append("crop")
        if not parts:
            return "nothing"
        return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]


class History:
    """Undo and redo stacks of :class:`Snapshot` following a :class:`ViewModel` (and, with
    :meth:`follow_framing`, a canvas's zoom and pan).

    A step is made of the *finished* values only: a framing change that comes to rest in the middle of a slider
    drag records the threshold the drag started from, not the one it has reached.

    Signals
    -------
    changed()
        What can be undone or redone changed (the Edit menu's texts and enabled states follow).
    """

    changed = Signal()

    def __init__(self, model: ViewModel, limit: int = 200) -> None:
        self._model = model
        self.limit = int(limit)
        self._undo: list[Snapshot] = []
        self._redo: list[Snapshot] = []
        self._get_framing: Callable[[], Framing] | None = None
        self._set_framing: Callable[[Framing], None] | None = None
        self._get_effects: Callable[[], Effects] | None = None
        self._set_effects: Callable[[Effects], None] | None = None
        self._set_crop: Callable[[object], None] | None = None
        self._same_volume: Callable[[], bool] = lambda: False
        self._crop_restored: Snapshot | None = None  # the state an undo or redo is cropping the volume to
        self._done = self._live()  # the last finished value of each part
        self._current: Snapshot | None = self._done
        self._applying = False
        model.rotation_change_finished.connect(lambda r: self._finish(rotation=np.array(r, dtype=float)))
        model.transfer_change_finished.connect(lambda tf: self._finish(transfer=tf))
        model.display_change_finished.connect(self._on_display_finished)
        model.display_changed.connect(self._on_display_changed)
        model.volume_changed.connect(self._on_volume_changed)

    def follow_framing(self, get: Callable[[], Framing], set_: Callable[[Framing], None]) -> None:
        """Undo the canvas's zoom and pan too: ``get`` reads the framing, ``set_`` restores one. Connect the
        canvas's finished framing changes to :meth:`record`."""
        self._get_framing, self._set_framing = get, set_
        self._done = replace(self._done, framing=self._framing())
        if self._current is not None:
            self._current = self._done

    def follow_effects(self, get: Callable[[], Effects], set_: Callable[[Effects], None]) -> None:
        """Undo the effects too: ``get`` reads them, ``set_`` restores them (``EffectsModel.restore``). Connect
        the EffectsModel's ``changed`` to :meth:`record_effects`."""
        self._get_effects, self._set_effects = get, set_
        self._done = replace(self._done, effects=get())
        if self._current is not None:
            self._current = replace(self._current, effects=self._done.effects)

    def follow_crop(self, set_: Callable[[object], None], same_volume: Callable[[], bool]) -> None:
        """Undo crops too: ``set_(bounds)`` crops the volume shown to a world box ((3, 2) LPS mm; None: the
        whole volume), in the background, keeping the framing (the undone state's); ``same_volume()`` says
        whether the volume being installed is the one shown, cropped or rebuilt (its history goes on), rather
        than a new file. Connect the installer's finished installs to :meth:`installed`."""
        self._set_crop, self._same_volume = set_, same_volume

    def installed(self, info: object) -> None:
        """A volume was installed: a new file starts a new history (its opening state: fitted or remembered
        framing); the volume shown, cropped, makes the crop a step (undoing it crops back)."""
        restored, self._crop_restored = self._crop_restored, None
        if self._current is not None and self._same_volume():
            if restored is not None and self._current is restored and _same_crop(restored.crop, _crop_of(info)):
                return  # an undone or redone crop: no new step
            parts: dict = {"crop": _crop_of(info)}
            framing = self._framing()
            if framing is not None:  # the crop's zoom to fit belongs to its step
                parts["framing"] = framing
            self._finish(**parts)
        else:
            self.clear()

    def record_effects(self, effects: Effects, finished: bool) -> None:
        """The effects changed: a step when the change is finished (a preset, a region's or slider's release);
        a drag's intermediate values are none."""
        if finished:
            self._finish(effects=effects)

    def _framing(self) -> Framing | None:
        if self._get_framing is None:
            return None
        zoom, u, v = (float(x) for x in self._get_framing())
        return zoom, u, v

    def _live(self) -> Snapshot:
        """The model's (and the canvas's) values now, finished or not."""
        d = self._model.display
        effects = self._get_effects() if self._get_effects is not None else Effects()
        return Snapshot(
            self._model.rotation,
            self._model.transfer,
            d.window,
            d.auto_window,
            d.invert,
            self._framing(),
            effects,
            _crop_of(self._model.info),
        )

    # ---------------------------------------------------------------------------------- recording
    def _on_volume_changed(self, _info: object) -> None:
        """A new volume: a new history, whose first state is the one the volume opens with (the installer's
        first finished change after it, then :meth:`clear` once it has been installed); the volume shown,
        cropped or rebuilt, keeps its history (:meth:`installed`)."""
        if self._current is not None and self._same_volume():
            return
        self.clear()
        self._current = None

    def _on_display_finished(self, d: DisplaySettings) -> None:
        self._finish(window=d.window, auto_window=d.auto_window, invert=d.invert)

    def _on_display_changed(self, d: DisplaySettings) -> None:
        """An auto fit to a new frame is no step, but the finished window is that fit (an undo back to auto
        window shows it at once, before any new frame)."""
        if not self._applying and self._done.auto_window and d.auto_window:
            self._done = replace(self._done, window=d.window)
            if self._current is not None and self._current.auto_window:
                self._current = replace(self._current, window=d.window)

    def record(self, *_args: object) -> None:
        """The canvas's zoom and pan came to rest: a step if they changed."""
        framing = self._framing()
        if framing is not None:
            self._finish(framing=framing)

    def _finish(self, **parts: object) -> None:
        """One part finished changing (``rotation``, ``transfer``, ``window``/``auto_window``/``invert``,
        ``framing``, ``effects``): a step when the finished state differs from the present one."""
        if self._applying:
            return
        self._done = new = replace(self._done, **parts)  # type: ignore[arg-type]
        if self._current is None:  # the opening state of a new volume
            self._current = new
            return
        if new == self._current:
            return
        self._undo.append(self._current)
        del self._undo[: -self.limit]
        self._redo.clear()
        self._current = new
        self.changed.emit()

    def clear(self) -> None:
        """Forget every step; the present state stays."""
        had = bool(self._undo or self._redo)
        self._undo.clear()
        self._redo.clear()
        self._done = self._current = self._live()
        if had:
            self.changed.emit()

    # ------------------------------------------------------------------------------------ queries
    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    def undo_text(self) -> str:
        """'Undo view change' and the like (plain 'Undo' when there is nothing to undo)."""
        if not self._undo or self._current is None:
            return "Undo"
        return f"Undo {self._undo[-1].change_to(self._current)} change"

    def redo_text(self) -> str:
        if not self._redo or self._current is None:
            return "Redo"
        return f"Redo {self._current.change_to(self._redo[-1])} change"

    # ------------------------------------------------------------------------------------ actions
    def undo(self) -> bool:
        """Go back one step; False when there is none. A zoom or pan not yet come to rest (a wheel zoom within
        the canvas's FRAMING_SETTLE_MS) becomes a step first, so undo goes back before it."""
        self.record()
        if not self._undo or self._current is None:
            return False
        self._redo.append(self._current)
        self._restore(self._undo.pop())
        return True

    def redo(self) -> bool:
        """Go forward one undone step; False when there is none."""
        if not self._redo or self._current is None:
            return False
        self._undo.append(self._current)
        self._restore(self._redo.pop())
        return True

    def _restore(self, state: Snapshot) -> None:
        self._current = self._done = state
        self._applying = True
        try:
            self._model.set_transfer(state.transfer, finished=True)
            self._model.set_rotation(state.rotation, finished=True)
            self._model.set_display(window=state.window, auto_window=state.auto_window, invert=state.invert)
            if state.framing is not None and self._set_framing is not None:
                self._set_framing(state.framing)
            if self._set_effects is not None:
                self._set_effects(state.effects)
            if self._set_crop is not None and not _same_crop(state.crop, _crop_of(self._model.info)):
                self._crop_restored = state  # built in the background, installed with the framing restored now
                self._set_crop(state.crop)
        finally:
            self._applying = False
        self.changed.emit()


def _crop_of(info: object) -> tuple[tuple[float, float], ...] | None:
    """The crop of a VolumeInfo as a Snapshot holds it (None: the whole volume, or no volume)."""
    record = getattr(info, "crop", None)
    if not record:
        return None
    return tuple((float(lo), float(hi)) for lo, hi in record["bounds_mm_lps"])


def _same_crop(a: tuple | None, b: tuple | None) -> bool:
    if a is None or b is None:
        return a is b
    return bool(np.allclose(a, b, rtol=0.0, atol=1e-6))
