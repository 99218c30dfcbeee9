"""ViewModel: the one owner of what is drawn (rotation, transfer function, display window) and its edit rules.

No Qt here: the signals are psygnal's, so the rules run and are tested without a display. Widgets bind to the
model directly (they call its setters and follow its signals); the render scheduler follows it too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from psygnal import Signal

from fvr_core import RenderRequest, TransferFunction, kept_fraction, named_view
from fvr_core.views import axis_angle_quaternion, quaternion_to_matrix

from .jobs import VolumeInfo

__all__ = ["DisplaySettings", "Framing", "ViewModel"]

#: the canvas's zoom and pan (:meth:`app.canvas.ImageCanvas.framing`): (zoom, pan right, pan down), the pan in
#: fractions of the image square's side, so it means the same part of the image in a window of any size
Framing = tuple[float, float, float]


@dataclass(frozen=True)
class DisplaySettings:
    """How a frame's line integrals map to grey levels.

    ``window`` is (low, high) in image units (value x mm); ``auto_window`` re-fits it to every shown frame;
    ``invert`` shows dense material dark, like X-ray film.
    """

    window: tuple[float, float] = (0.0, 1.0)
    auto_window: bool = True
    invert: bool = False

    @property
    def level(self) -> float:
        return 0.5 * (self.window[0] + self.window[1])

    @property
    def width(self) -> float:
        return self.window[1] - self.window[0]


class ViewModel:
    """Rotation, transfer function and display settings of the view, and the rules for editing them.

    Setters emit only on a real change. ``finished=False`` marks an intermediate value of a drag.

    Signals
    -------
    rotation_changed(object)
        A new (3, 3) rotation while the user is still dragging.
    rotation_change_finished(object)
        The rotation after a drag, a button or a key press (final quality is due).
    transfer_changed(object)
        A new TransferFunction during a slider or line drag.
    transfer_change_finished(object)
        The transfer function after a release, a typed value or a mode change.
    display_changed(object)
        New DisplaySettings (window, auto window, invert), also during a window drag and at each auto fit.
    display_change_finished(object)
        The DisplaySettings after a drag's release, a typed level or width, a button or a key.
    volume_changed(object)
        The VolumeInfo of the volume now shown (None: none), whose value range the edit rules use.
    """

    rotation_changed = Signal(object)
    rotation_change_finished = Signal(object)
    transfer_changed = Signal(object)
    transfer_change_finished = Signal(object)
    display_changed = Signal(object)
    display_change_finished = Signal(object)
    volume_changed = Signal(object)

    def __init__(self) -> None:
        self._rotation = named_view("anterior")
        self._transfer = TransferFunction.threshold(300.0)
        self._display = DisplaySettings()
        self._info: VolumeInfo | None = None

    # -------------------------------------------------------------------------------------------- volume
    @property
    def info(self) -> VolumeInfo | None:
        """The volume shown (its value range and grid), or None."""
        return self._info

    def set_volume(self, info: VolumeInfo | None) -> None:
        self._info = info
        self.volume_changed.emit(info)

    # ------------------------------------------------------------------------------------------ rotation
    @property
    def rotation(self) -> np.ndarray:
        """A copy of the current (3, 3) rotation (columns: image right, image down, viewing direction)."""
        return self._rotation.copy()

    def set_rotation(self, rotation: np.ndarray, finished: bool = True) -> None:
        """Set the view rotation (re-orthonormalised); emits rotation_changed or rotation_change_finished."""
        r = np.asarray(rotation, dtype=float)
        u, _, vt = np.linalg.svd(r)
        r = u @ vt
        changed = not np.allclose(r, self._rotation, atol=1e-12)
        self._rotation = r
        if finished:
            self.rotation_change_finished.emit(r.copy())
        elif changed:
            self.rotation_changed.emit(r.copy())

    def set_view(self, name: str) -> None:
        """One of the six patient views (fvr_core.named_view)."""
        self.set_rotation(named_view(name), finished=True)

    def roll(self, degrees: float) -> None:
        """Turn the image in its plane (clockwise for positive degrees)."""
        r = self.rotation
        turn = quaternion_to_matrix(axis_angle_quaternion(r[:, 2], math.radians(degrees)))
        self.set_rotation(turn @ r, finished=True)

    # ------------------------------------------------------------------------------------------ transfer
    @property
    def transfer(self) -> TransferFunction:
        return self._transfer

    def set_transfer(self, transfer: TransferFunction, finished: bool = True) -> None:
        """Set the transfer function; emits transfer_changed (drag) or transfer_change_finished."""
        if not isinstance(transfer, TransferFunction):
            raise TypeError(f"`transfer` must be a TransferFunction, got {type(transfer).__name__}")
        changed = transfer != self._transfer
        self._transfer = transfer
        if finished:
            self.transfer_change_finished.emit(transfer)
        elif changed:
            self.transfer_changed.emit(transfer)

    def snap(self, value: float) -> float:
        """A threshold from the mouse or a key, rounded to a whole number on integer data (whole HU)."""
        return float(round(value)) if self._info is not None and self._info.integer_values else float(value)

    def set_mode(self, mode: str, hi: float | None = None) -> None:
        """Switch the transfer function's mode; a window gets ``hi`` (default: the current upper edge), or the
        top of the value range when that edge is missing or not above the threshold."""
        tf = self._transfer
        hi = tf.hi if hi is None else hi
        if mode == "window" and (hi is None or hi <= tf.lo) and self._info is not None:
            hi = self._info.value_range[1]
        self.set_transfer(TransferFunction(mode, tf.lo, hi if mode == "window" else None, tf.soft))

    def set_threshold(self, tau: float, finished: bool = True) -> None:
        """Set the threshold (a window's lower edge; the upper edge moves up with it when passed)."""
        tf = self._transfer
        hi = tf.hi if tf.mode == "window" else None
        if hi is not None and tau > hi:
            hi = tau
        self.set_transfer(TransferFunction(tf.mode, float(tau), hi, tf.soft), finished=finished)

    def nudge_threshold(self, steps: int) -> None:
        """Move the threshold by ``steps`` steps of 1/400 of the value range (at least 1 on integer or unit
        data), snapped and clamped to the range."""
        if self._info is None:
            return
        lo, hi = self._info.value_range
        step = max(1.0, (hi - lo) / 400.0) if self._info.units or self._info.integer_values else (hi - lo) / 400.0
        self.set_threshold(float(np.clip(self.snap(self._transfer.lo + steps * step), lo, hi)))

    def set_edges(self, lo: float | None, hi: float | None, finished: bool) -> None:
        """Move the threshold (``lo``) or the window's upper edge (``hi``) as the histogram's lines do: snapped,
        and a window's edges never cross (the upper edge dragged below the lower one swaps them)."""
        tf = self._transfer
        new_lo = tf.lo if lo is None else self.snap(lo)
        new_hi = tf.hi if hi is None else self.snap(hi)
        if tf.mode == "window" and new_hi is not None and new_hi < new_lo:
            new_lo, new_hi = (new_hi, new_lo) if lo is None else (new_lo, new_lo)
        self.set_transfer(
            TransferFunction(tf.mode, new_lo, new_hi if tf.mode == "window" else None, tf.soft), finished=finished
        )

    def keeps_nothing(self, transfer: TransferFunction | None = None) -> bool:
        """Whether ``transfer`` (default: the current one) keeps no voxel of the volume (an empty image)."""
        info = self._info
        tf = self._transfer if transfer is None else transfer
        return info is not None and kept_fraction(info.values, info.hist, info.floor, tf) == 0.0

    # ------------------------------------------------------------------------------------------- display
    @property
    def display(self) -> DisplaySettings:
        return self._display

    def set_display(self, finished: bool = True, **changes) -> None:
        """Change display fields (window, auto_window, invert); emits display_changed on a real change, then
        display_change_finished unless ``finished`` is False (a drag's intermediate value, an auto fit)."""
        if "window" in changes:
            lo, hi = (float(v) for v in changes["window"])
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise ValueError(f"the display window must be two finite numbers, got {changes['window']}")
            if hi <= lo:
                hi = lo + max(1e-6, abs(lo) * 1e-6)
            changes["window"] = (lo, hi)
        new = replace(self._display, **changes)
        if new != self._display:
            self._display = new
            self.display_changed.emit(new)
        if finished:
            self.display_change_finished.emit(self._display)

    # ------------------------------------------------------------------------------------------- request
    def to_request(
        self, quality: str = "final", image_size: int | None = None, antialias: bool = False
    ) -> RenderRequest:
        """A RenderRequest capturing the current rotation and transfer function."""
        return RenderRequest(self.rotation, self._transfer, quality, image_size, antialias)

    def shows(self, rotation: np.ndarray, transfer: TransferFunction) -> bool:
        """Whether a frame of ``rotation`` and ``transfer`` shows the current state."""
        return transfer == self._transfer and np.allclose(rotation, self._rotation, atol=1e-9)
