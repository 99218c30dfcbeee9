"""PresetController: the Presets menu (built-in CT presets, the user's own, saving and loading them)."""

from __future__ import annotations

import os
from collections.abc import Callable

from PySide6.QtCore import QObject
from PySide6.QtGui import QAction
from PySide6.QtWidgets import QFileDialog, QInputDialog, QMenu, QWidget

from .model import ViewModel
from .presets import BUILTIN_PRESETS, Preset, PresetError, PresetStore, load_presets

__all__ = ["PresetController", "label"]

_FILTER = "Transfer-function presets (*.json)"


def label(preset: Preset) -> str:
    """What a preset keeps, for its menu entry: '≥ 250 HU, soft edge 100 HU', '-950 to -300 HU'."""
    u = f" {preset.units}" if preset.units else ""
    if preset.mode == "window":
        kept = f"{preset.lo:g} to {preset.hi:g}{u}"
    else:
        kept = f"{'≥' if preset.mode == 'above' else '<'} {preset.lo:g}{u}"
    return kept + (f", soft edge {preset.soft:g}{u}" if preset.soft else "")


class PresetController(QObject):
    """Builds ``menu`` from ``store`` for the volume shown (presets for other units are shown disabled) and
    applies a chosen preset to the model (one undo step). ``preset_actions`` maps each preset's name to its
    action in the menu as last built."""

    def __init__(
        self,
        parent_widget: QWidget,
        model: ViewModel,
        store: PresetStore,
        show_error: Callable[..., None],
        status: Callable[[str, int], None],
    ) -> None:
        super().__init__(parent_widget)
        self._parent, self._model, self.store = parent_widget, model, store
        self._show_error, self._status = show_error, status
        self.menu = QMenu("&Presets", parent_widget)
        self.menu.setToolTipsVisible(True)
        self.preset_actions: dict[str, QAction] = {}
        self.act_save = QAction("Save current as preset…", self)
        self.act_save.setStatusTip("Keep the current transfer function under a name (in your presets file)")
        self.act_save.triggered.connect(lambda _=False: self.save_current())
        self.act_export = QAction("Save presets to file…", self)
        self.act_export.setStatusTip("Write your presets to a JSON file (to keep or to share)")
        self.act_export.triggered.connect(lambda _=False: self.export_dialog())
        self.act_import = QAction("Load presets from file…", self)
        self.act_import.setStatusTip("Add the presets of a JSON presets file to yours")
        self.act_import.triggered.connect(lambda _=False: self.import_dialog())
        self.menu.aboutToShow.connect(self.rebuild)
        model.volume_changed.connect(lambda _info: self.rebuild())
        self.rebuild()
        if store.problem:
            status(f"Your presets were not read: {store.problem}", 10000)

    def _units(self) -> str | None:
        info = self._model.info
        return None if info is None else info.units

    def rebuild(self) -> None:
        """The menu's entries for the volume shown."""
        self.menu.clear()
        self.preset_actions = {}
        units = self._units()
        builtin = list(self.store.for_units(units)[0]) if units is not None else []
        user = list(self.store.for_units(units)[1]) if units is not None else []
        header = self.menu.addAction("For CT in HU")
        header.setEnabled(False)
        for preset in BUILTIN_PRESETS:
            self._add(preset, preset in builtin)
        self.menu.addSeparator()
        if self.store.user:
            mine = self.menu.addAction("Yours")
            mine.setEnabled(False)
            for preset in self.store.user:
                self._add(preset, preset in user)
            self.menu.addSeparator()
        self.act_save.setEnabled(units is not None)
        for act in (self.act_save, self.act_export, self.act_import):
            self.menu.addAction(act)

    def _add(self, preset: Preset, enabled: bool) -> None:
        tf = preset.transfer()
        act = self.menu.addAction(f"{preset.name}   ({label(preset)})")
        act.setToolTip(preset.description or tf.describe())
        act.setStatusTip(preset.description)
        act.setEnabled(enabled)
        if not enabled and self._model.info is not None:
            act.setToolTip(f"for data in {preset.units}; this volume is in {self._model.info.units or 'no unit'}")
        act.triggered.connect(lambda _=False, p=preset: self.apply(p))
        self.preset_actions[preset.name] = act

    def apply(self, preset: Preset) -> None:
        """Set the preset's transfer function (one step to undo)."""
        if self._model.info is None:
            return
        tf = preset.transfer()
        self._model.set_transfer(tf, finished=True)
        units = f" {self._model.info.units}" if self._model.info.units else ""
        self._status(f"Preset {preset.name}: {tf.describe()}{units}", 6000)

    # ------------------------------------------------------------------------------------- user's own
    def save_current(self, name: str | None = None) -> bool:
        """Keep the current transfer function as a user preset (asks for its name unless given)."""
        info = self._model.info
        if info is None:
            return False
        if name is None:
            name, ok = QInputDialog.getText(self._parent, "Save preset", "Name of the preset:")
            if not ok:
                return False
        if not name.strip():
            self._show_error("Save preset", "A preset needs a name; nothing was saved.")
            return False
        try:
            self.store.add(Preset.from_transfer(name, self._model.transfer, info.units))
        except (OSError, ValueError) as exc:
            self._show_error("Save preset", f"Could not save the preset: {exc}")
            return False
        self.rebuild()
        self._status(f"Saved the preset {name.strip()} in {self.store.path}", 6000)
        return True

    def export_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(
            self._parent, "Save presets", os.path.join(os.path.expanduser("~"), "fvr-presets.json"), _FILTER
        )
        if path:
            self.export_to(path)

    def export_to(self, path: str) -> bool:
        try:
            n = self.store.export(path)
        except (OSError, ValueError) as exc:
            self._show_error("Save presets", f"Could not save {os.path.basename(path)}: {exc}")
            return False
        self._status(f"Saved {n} preset{'s' * (n != 1)} to {path}", 6000)
        return True

    def import_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self._parent, "Load presets", os.path.expanduser("~"), _FILTER)
        if path:
            self.import_from(path)

    def import_from(self, path: str) -> bool:
        try:
            n = self.store.merge(load_presets(path))
        except PresetError as exc:
            self._show_error("Load presets", str(exc))
            return False
        except OSError as exc:
            self._show_error("Load presets", f"Could not keep the presets: {exc}")
            return False
        self.rebuild()
        self._status(f"Loaded {n} preset{'s' * (n != 1)} from {os.path.basename(path)}", 6000)
        return True
