"""RecentFiles: the File menu's "Open recent": how each volume was opened, so it reopens the same way."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from typing import Any

from PySide6.QtCore import QObject, QSettings, Signal
from PySide6.QtWidgets import QMenu

from fvr_core.io import RawParams

from .jobs import PrepareJob, VolumeInfo

__all__ = ["RecentFiles", "MAX_RECENT"]

MAX_RECENT = 10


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
        self.update_menu()

    def add(self, job: PrepareJob | None, info: VolumeInfo) -> None:
        """Remember how the volume shown was opened (path, and the raw layout, series, downsample and spacing
        it took), so Open recent reopens it the same way without asking again."""
        if self._scripted or not info.path:
            return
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
            if job.series_uid:
                entry["series_uid"] = job.series_uid
            if job.downsample != 1:
                entry["downsample"] = job.downsample
            if job.spacing is not None:
                entry["spacing"] = list(job.spacing)
        recent = [
            e for e in self.entries() if (e["path"], e.get("series_uid")) != (entry["path"], entry.get("series_uid"))
        ]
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
        """Reopen a remembered entry as it was opened (a damaged one afresh, with a message)."""
        raw = None
        try:
            if "raw" in entry:
                raw = RawParams(
                    tuple(entry["raw"]["shape"]),
                    entry["raw"]["dtype"],
                    entry["raw"]["endian"],
                    tuple(entry["raw"]["spacing"]),
                    int(entry["raw"]["offset"]),
                )
            spacing = tuple(float(v) for v in entry["spacing"]) if "spacing" in entry else None
            downsample = int(entry.get("downsample", 1))
        except (KeyError, TypeError, ValueError) as exc:  # a damaged settings file: open it as new
            self._status(f"The remembered settings of {entry['path']} are unusable ({exc}); opening it afresh", 8000)
            raw, spacing, downsample = None, None, 1
        self.open_requested.emit(
            {
                "path": entry["path"],
                "raw": raw,
                "series_uid": entry.get("series_uid"),
                "downsample": downsample,
                "spacing": spacing,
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
