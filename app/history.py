"""History: undo and redo of the transfer function and the view rotation (no Qt).

A step is what the model reports as *finished*: a slider or histogram-line release, a typed value, a mode, a
preset, a view key, a roll, the end of a trackball drag. The intermediate values of a drag never become steps,
so a whole drag is undone at once. Undoing sets the model back through its setters (the panels and the
renderer follow as for any edit) without recording a new step. A newly opened volume starts a new history.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from psygnal import Signal

from fvr_core import TransferFunction

from .model import ViewModel

__all__ = ["History", "Snapshot"]


@dataclass(frozen=True, eq=False)
class Snapshot:
    """The undoable state: the rotation and the transfer function."""

    rotation: np.ndarray
    transfer: TransferFunction

    def same_view(self, other: Snapshot) -> bool:
        return bool(np.allclose(self.rotation, other.rotation, atol=1e-9))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Snapshot) and self.transfer == other.transfer and self.same_view(other)

    __hash__ = None  # type: ignore[assignment]

    def change_to(self, other: Snapshot) -> str:
        """What changes from this state to ``other``, for the Edit menu ('view', 'transfer function', both)."""
        parts = [] if self.same_view(other) else ["view"]
        if self.transfer != other.transfer:
            parts.append("transfer function")
        return " and ".join(parts) or "nothing"


class History:
    """Undo and redo stacks of :class:`Snapshot` following a :class:`ViewModel`.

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
        self._current: Snapshot | None = self._snapshot()
        self._applying = False
        model.rotation_change_finished.connect(self._on_finished)
        model.transfer_change_finished.connect(self._on_finished)
        model.volume_changed.connect(self._on_volume_changed)

    def _snapshot(self) -> Snapshot:
        return Snapshot(self._model.rotation, self._model.transfer)

    # ---------------------------------------------------------------------------------- recording
    def _on_volume_changed(self, _info: object) -> None:
        """A new volume: a new history, whose first state is the one the volume opens with (the installer's
        first finished change after it, which sets the initial view)."""
        self.clear()
        self._current = None

    def _on_finished(self, _value: object) -> None:
        if self._applying:
            return
        new = self._snapshot()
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
        self._current = self._snapshot()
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
        """Go back one step; False when there is none."""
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
        self._current = state
        self._applying = True
        try:
            self._model.set_transfer(state.transfer, finished=True)
            self._model.set_rotation(state.rotation, finished=True)
        finally:
            self._applying = False
        self.changed.emit()
