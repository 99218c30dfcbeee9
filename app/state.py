"""ViewState: the one owner of what is drawn (rotation, transfer function, display window); widgets show it."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from PySide6.QtCore import QObject, Signal

from fvr_core import RenderRequest, TransferFunction, named_view

__all__ = ["DisplaySettings", "ViewState"]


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


class ViewState(QObject):
    """Rotation, transfer function and display settings of the main window's view.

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
        New DisplaySettings (window, auto window, invert).
    """

    rotation_changed = Signal(object)
    rotation_change_finished = Signal(object)
    transfer_changed = Signal(object)
    transfer_change_finished = Signal(object)
    display_changed = Signal(object)

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._rotation = named_view("anterior")
        self._transfer = TransferFunction.threshold(300.0)
        self._display = DisplaySettings()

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

    # ------------------------------------------------------------------------------------------- display
    @property
    def display(self) -> DisplaySettings:
        return self._display

    def set_display(self, **changes) -> None:
        """Change display fields (window, auto_window, invert); emits display_changed on a real change."""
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

    # ------------------------------------------------------------------------------------------- request
    def to_request(self, quality: str = "final", image_size: int | None = None,
                   antialias: bool = False) -> RenderRequest:
        """A RenderRequest capturing the current rotation and transfer function."""
        return RenderRequest(self.rotation, self._transfer, quality, image_size, antialias)
