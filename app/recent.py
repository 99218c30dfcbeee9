"""RecentFiles: the File menu's "Open recent": how each volume was opened (with its crop), so it reopens the same
way, and the transfer function, view, zoom and pan and effects (colour classes, depth cue, shading) it was last shown
with (per file: the next patient's file opens with the defaults)."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from typing import Any

import numpy as np
from PySide6.QtCore import QObject, QSettings, Signal
from PySide6.QtWidgets import QMenu

from fvr_core import TransferFunction
from fvr_core.effects import Effects
from fvr_core.io import RawParams

from .jobs import PrepareJob, VolumeInfo
from .model import Framing

__all__ = ["RecentFiles", "MAX_RECENT"]

MAX_RECENT = 10
#: what is remembered of each file's last showing
REMEMBERED = ("transfer", "rotation", "framing", "effects", "effects_preset")


def _key(entry: dict) -> tuple[str, str | None]:
    return entry["path"], entry.get("series_uid")


class RecentFiles(QObject):
    """The remembered opens (path, and the raw layout, series, downsample and spacing each took), newest first,
    in the settings and in ``menu``.

    Signals
    -------
    open_requested(object)
        An entry was chosen: the keyword arguments of ``OpenController.open_path`` that reopen it.
    """

    open_requested = Signal(object)

    def __init__(
        self,
        menu: QMenu,
        settings: QSettings,
        scripted: bool,
        status: Callable[[str, int], None],
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self._menu, self._settings = menu, settings
        self._scripted, self._status = scripted, status
        self._current: tuple[str, str | None] | None = None  # the entry of the volume shown, if it has one
        self.update_menu()

    @staticmethod
    def entry_for(job: PrepareJob | None, info: VolumeInfo) -> dict | None:
        """The entry that reopens the volume of ``job``/``info`` (None: it has no file, like the phantom)."""
        if not info.path:
            return None
        entry: dict[str, Any] = {"path": info.path, "label": info.name}
        if job is not None and isinstance(job.source, str):
            entry["path"] = job.source
            if job.raw is not None:
                r = job.raw
                entry["raw"] = {
                    "shape": list(r.shape),
                    "dtype": r.dtype,
                    "endian": r.endian,
                    "spacing": list(r.spacing),
                    "offset": r.offset,
                }
                if r.orientation is not None:
                    entry["raw"]["orientation"] = r.orientation
            if job.series_uid:
                entry["series_uid"] = job.series_uid
            if job.downsample != 1:
                entry["downsample"] = job.downsample
            if job.spacing is not None:
                entry["spacing"] = list(job.spacing)
            if job.crop_mm is not None and info.crop is not None:
                # the box asked for (it gives the same voxels again) and what it gave (to tell a changed file)
                entry["crop"] = {
                    "bounds_mm": [[float(v) for v in row] for row in np.asarray(job.crop_mm, float)],
                    "record": info.crop,
                }
        return entry

    def remembered(self, job: PrepareJob | None, info: VolumeInfo) -> dict:
        """What was remembered of this file's last showing (``transfer``: a dict, ``rotation``: 9 numbers,
        ``framing``: the canvas's zoom and pan, 3 numbers, ``effects``: ``Effects.to_dict``, ``effects_preset``: the
        class preset's name), or ``{}`` for a file never opened before."""
        entry = self.entry_for(job, info)
        if entry is None or self._scripted:
            return {}
        for e in self.entries():
            if _key(e) == _key(entry):
                return {k: e[k] for k in REMEMBERED if k in e}
        return {}

    def remember_view(
        self,
        transfer: TransferFunction,
        rotation: np.ndarray,
        framing: Framing | None = None,
        effects: Effects | None = None,
        preset: str = "",
    ) -> None:
        """Store the transfer function, view rotation, framing (the canvas's zoom and pan) and effects (with the
        name of the class preset they came from) with the entry of the volume shown (if it has one)."""
        if self._scripted or self._current is None:
            return
        entries = self.entries()
        for e in entries:
            if _key(e) == self._current:
                e["transfer"] = transfer.to_dict()
                e["rotation"] = [round(float(x), 12) for x in np.asarray(rotation, dtype=float).ravel()]
                if framing is not None:
                    e["framing"] = [round(float(x), 9) for x in framing]
                if effects is not None:
                    e["effects"] = effects.to_dict(keep_light=True)
                    e["effects_preset"] = preset if effects.classes else ""
                self._settings.setValue("files/recent", json.dumps(entries[:MAX_RECENT]))
                return

    def add(self, job: PrepareJob | None, info: VolumeInfo) -> None:
        """Remember how the volume shown was opened (path, and the raw layout, series, downsample, spacing and
        crop it took), so Open recent reopens it the same way without asking again; the transfer function and view
        remembered for it stay, and its later changes are stored with it (:meth:`remember_view`)."""
        entry = self.entry_for(job, info)
        self._current = None if entry is None or self._scripted else _key(entry)
        if entry is None or self._scripted:
            return
        before = {**self.remembered(job, info)}  # what this file was shown with stays with it
        entry.update(before)
        recent = [e for e in self.entries() if _key(e) != _key(entry)]
        recent.insert(0, entry)
        self._settings.setValue("files/recent", json.dumps(recent[:MAX_RECENT]))
        self.update_menu()

    def entries(self) -> list[dict]:
        """The remembered opens, newest first (entries of older versions, plain paths, are read too)."""
        try:
            value = json.loads(str(self._settings.value("files/recent", "[]")))
        except ValueError:
            return []
        if not isinstance(value, list):
            return []
        out = []
        for e in value:
            if isinstance(e, str):
                out.append({"path": e})
            elif isinstance(e, dict) and isinstance(e.get("path"), str):
                out.append(e)
        return out

    def paths(self) -> list[str]:
        return [e["path"] for e in self.entries()]

    def open(self, entry: dict) -> None:
        """Reopen a remembered entry as it was opened, with its crop (a damaged one afresh, with a message; a crop
        that no longer fits the file is dropped by the prepare worker, ``PrepareJob.crop_check``)."""
        raw = None
        crop_mm, crop_check = None, None
        try:
            if "raw" in entry:
                raw = RawParams(
                    tuple(entry["raw"]["shape"]),
                    entry["raw"]["dtype"],
                    entry["raw"]["endian"],
                    tuple(entry["raw"]["spacing"]),
                    int(entry["raw"]["offset"]),
                    entry["raw"].get("orientation"),
                )
            spacing = tuple(float(v) for v in entry["spacing"]) if "spacing" in entry else None
            downsample = int(entry.get("downsample", 1))
            if "crop" in entry:
                crop_mm = tuple(tuple(float(v) for v in row) for row in entry["crop"]["bounds_mm"])
                crop_check = dict(entry["crop"]["record"])
                if len(crop_mm) != 3 or any(len(row) != 2 for row in crop_mm):
                    raise ValueError(f"a crop box needs three (low, high) pairs, got {entry['crop']['bounds_mm']}")
        except (KeyError, TypeError, ValueError) as exc:  # a damaged settings file: open it as new
            self._status(f"The remembered settings of {entry['path']} are unusable ({exc}); opening it afresh", 8000)
            raw, spacing, downsample, crop_mm, crop_check = None, None, 1, None, None
        self.open_requested.emit(
            {
                "path": entry["path"],
                "raw": raw,
                "series_uid": entry.get("series_uid"),
                "downsample": downsample,
                "spacing": spacing,
                "crop_mm": crop_mm,
                "crop_check": crop_check,
            }
        )

    def clear(self) -> None:
        self._settings.setValue("files/recent", "[]")
        self.update_menu()

    def update_menu(self) -> None:
        self._menu.clear()
        recent = self.entries()
        for i, entry in enumerate(recent):
            label = entry.get("label") or os.path.basename(entry["path"].rstrip(os.sep))
            act = self._menu.addAction(f"&{(i + 1) % 10} {label}")
            act.setStatusTip(entry["path"])
            act.triggered.connect(lambda _=False, e=entry: self.open(e))
        if recent:
            self._menu.addSeparator()
            self._menu.addAction("Clear list", self.clear)
        self._menu.setEnabled(bool(recent))
