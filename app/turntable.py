"""TurntableExports: the turntable of the view (GIF or MP4), framed as the image export (the visible region),
grey or with the effects shown (colour classes in RGB, depth cue, shading; each frame settled, as the colour
Save image renders it), with a JSON sidecar and a progress dialog that paints at once and cancels. Part of
ExportController."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QApplication, QFileDialog, QProgressDialog

from fvr_core.effects import Effects

from .dialogs import TurntableDialog
from .export import effects_at, settle_extension, target_problem
from .jobs import TurntableJob
from .movie import MOVIE_SUFFIXES, turntable_record

__all__ = ["TurntableExports", "TURNTABLE_FILTERS", "TURNTABLE_MAX_SIDE"]

TURNTABLE_FILTERS = {"Animated GIF (*.gif)": ".gif", "MP4 video (*.mp4)": ".mp4"}
#: most pixels per side of a turntable frame (the region is rendered coarser beyond it: a movie of 36+ frames)
TURNTABLE_MAX_SIDE = 720


class TurntableExports:
    """ExportController's turntable methods (it provides the model, service, scheduler, dialogs and messages)."""

    def open_progress(self, title: str, text: str, maximum: int, cancel) -> QProgressDialog:
        """A window-modal progress dialog, painted before the work starts (not a black box until the first
        progress report), whose Cancel calls ``cancel``."""
        dialog = QProgressDialog(text, "Cancel", 0, maximum, self._parent)
        dialog.setWindowTitle(title)
        dialog.setWindowModality(Qt.WindowModality.WindowModal)
        dialog.setMinimumDuration(0)
        dialog.canceled.connect(cancel)
        dialog.show()
        dialog.repaint()  # paint now, synchronously
        QApplication.processEvents()
        self.progress_dialog = dialog
        return dialog

    def _effects_shown(self) -> Effects | None:
        """The effects shown (colour classes, depth cue or shading), or None: the grey X-ray."""
        effects = self._scheduler.effects() if self._scheduler.effects is not None else None
        return effects if effects is not None and effects.active else None

    def turntable_dialog(self) -> None:
        if self._scheduler.frame is None or self._model.info is None:
            return
        dialog = TurntableDialog(self._parent)
        if dialog.exec() != TurntableDialog.DialogCode.Accepted:
            return
        path, chosen = QFileDialog.getSaveFileName(
            self._parent,
            "Save turntable",
            os.path.join(self._export_folder(), "turntable.gif"),
            ";;".join(TURNTABLE_FILTERS),
        )
        if not path:
            return
        try:
            final = settle_extension(path, MOVIE_SUFFIXES, TURNTABLE_FILTERS.get(chosen, ".gif"))
        except ValueError as exc:
            self._show_error("Turntable", str(exc))
            return
        # the dialog confirmed only the name it returned; 'movie' typed over an existing movie.gif is asked here
        if final != path and Path(final).exists() and not self._confirm_overwrite([Path(final)]):
            self._status("Not saved: the file exists.", 5000)
            return
        self.export_turntable(final, int(dialog.frames.value()), float(dialog.fps.value()))

    def export_turntable(self, path: str, n_frames: int = 36, fps: float = 12.0) -> None:
        """Render a turntable (GIF or MP4 by the extension) of the region visible on the canvas, in the
        background, with a progress dialog that can cancel it (after checking that the file can be written: no
        frame is rendered for a target that would fail). With effects shown each frame is their frame at that
        rotation, RGB for colour classes, its transfer functions settled (exact) when refinement is on, and the
        sidecar lists them as the colour image's does."""
        problem = target_problem(path)
        if problem is None and Path(path).suffix.lower() not in MOVIE_SUFFIXES:
            problem = f"a turntable is a .gif or .mp4 file, not {Path(path).suffix or 'a name without extension'}"
        if problem is not None:
            self._show_error("Turntable", f"Cannot save the turntable: {problem}")
            return
        frame, info = self._scheduler.frame, self._model.info
        region = self.visible_region() if frame is not None and info is not None else None
        if region is not None and max(region.shape) > TURNTABLE_MAX_SIDE:
            region = self.visible_region(region.pixel_size * max(region.shape) / TURNTABLE_MAX_SIDE)
        if frame is None or info is None or region is None:
            self._show_error("Turntable", "No part of the image is visible: zoom or pan it into view and try again.")
            return
        display, scheduler, shown = self._model.display, self._scheduler, frame.geometry
        axis = np.asarray(shown.rotation)[:, 1]
        effects = self._effects_shown()
        if effects is not None:  # the relief shown in mm, on the turntable's pixels
            effects = effects_at(effects, shown.pixel_size, region.pixel_size)
        record = turntable_record(
            info,
            self._model.transfer.to_dict(),
            region.to_dict(shown),
            n_frames,
            fps,
            axis,
            display.invert,
            None if effects is None else effects.to_dict(region.pixel_size),
        )
        job = TurntableJob(
            path,
            self._model.rotation,
            self._model.transfer,
            n_frames,
            fps,
            None if display.auto_window else display.window,
            display.invert,
            scheduler.render_size(),
            scheduler.antialias,
            centre=region.geometry(shown).centre,
            pivot=None if info.center is None else np.asarray(info.center, dtype=float),
            pixel_size=region.pixel_size,
            shape=region.shape,
            record=record,
            effects=effects,
            refine=scheduler.refine_enabled,
        )
        self.last_region = region
        rows, cols = region.shape
        what = "" if effects is None else (" in colour" if effects.classes else " with depth cue and shading")
        self.open_progress(
            "Turntable",
            f"Rendering the turntable{what}: {n_frames} frames of {cols} x {rows} pixels…",
            n_frames,
            self._service.cancel_turntable,
        )
        self._service.render_turntable(job)

    def _on_turntable_progress(self, done: int, total: int) -> None:
        dialog = self.progress_dialog
        if dialog is not None:  # steps: frames, or each class's image of each frame
            if dialog.maximum() != total:
                dialog.setMaximum(total)
            dialog.setValue(done)

    def _on_turntable_finished(self, path: str) -> None:
        self._close_progress()
        self._saved_message = f"Saved the turntable to {path} and {Path(path).name}.json"
        self._hold(self._saved_message, 8000)

    def _on_turntable_failed(self, message: str) -> None:
        self._close_progress()
        self._show_error("Turntable", message)

    def _on_turntable_cancelled(self) -> None:
        self._close_progress()
        self._hold("Turntable cancelled: nothing was written", 5000)
