"""ExportController: Save image, Copy image and the turntable (dialogs, overwrite questions, progress)."""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import QObject, QSettings, QStandardPaths
from PySide6.QtGui import QActionGroup, QGuiApplication, QImage
from PySide6.QtWidgets import QFileDialog, QInputDialog, QLineEdit, QMenu, QMessageBox, QProgressDialog, QWidget

from fvr_core import ImageGeometry
from fvr_core.display import to_uint8 as window_to_uint8
from fvr_core.effects import Effects

from .burn_in import annotation_overlay
from .export import (
    EXPORT_FILTERS,
    EXPORT_SUFFIXES,
    MAX_EXPORT_SIDE,
    ExportRegion,
    effects_at,
    export_frame,
    export_paths,
    settle_extension,
    target_problem,
    visible_region,
)
from .jobs import ExportJob
from .model import ViewModel
from .panels import PanelSync
from .scheduler import RenderScheduler
from .service import RenderService
from .turntable import TurntableExports

__all__ = ["ExportController", "EXPORT_RESOLUTIONS", "default_export_folder"]

#: the pixels Save image renders at (File > Export resolution): key -> (menu text, finest voxel spacing divided
#: by this; None: the data's resolution, or the screen's pixels where finer)
EXPORT_RESOLUTIONS = {
    "auto": ("Data's resolution, at least the screen's", None),
    "data": ("Data's resolution (finest voxel spacing)", 1.0),
    "double": ("Twice the data's resolution", 2.0),
}


def default_export_folder() -> str:
    """The user's pictures folder, else documents, else home (QStandardPaths: the platform's own)."""
    L = QStandardPaths.StandardLocation
    for where in (L.PicturesLocation, L.DocumentsLocation, L.HomeLocation):
        folder = QStandardPaths.writableLocation(where)
        if folder and os.path.isdir(folder):
            return folder
    return os.path.expanduser("~")


class ExportController(TurntableExports, QObject):
    """Writes what is shown: the region of the view visible on the canvas (image and JSON sidecar), rendered
    afresh at the data's resolution in the render thread, or a turntable of the current view.

    ``progress_dialog`` is the turntable's or the export's progress dialog while one is rendered, else None;
    ``last_region`` the ExportRegion of the last export started.
    """

    def __init__(
        self,
        parent_widget: QWidget,
        model: ViewModel,
        service: RenderService,
        scheduler: RenderScheduler,
        panels: PanelSync,
        settings: QSettings,
        show_error: Callable[..., None],
        status: Callable[[str, int], None],
        hold: Callable[[str, int], None] | None = None,
    ) -> None:
        super().__init__(parent_widget)
        self._parent, self._model, self._service, self._scheduler = parent_widget, model, service, scheduler
        self._panels, self._settings = panels, settings
        #: Save image hands over to this when it returns True (app.effects_panel: an image with effects is shown)
        self.effects_save: Callable[[], bool] | None = None
        # every message here answers the user ("Saved ...", "Not saved: ..."): kept long enough to read, and shown
        # at once even while the previous one is held
        self._show_error, self._status = show_error, hold or status
        self._hold = self._status
        self.progress_dialog: QProgressDialog | None = None
        self.last_region: ExportRegion | None = None
        self._saved_message = ""  # shown again once the view has settled after an export (see _on_export_finished)
        scheduler.view_settled.connect(self._repeat_saved_message)
        service.turntable_progress.connect(self._on_turntable_progress)
        service.turntable_finished.connect(self._on_turntable_finished)
        service.turntable_failed.connect(self._on_turntable_failed)
        service.turntable_cancelled.connect(self._on_turntable_cancelled)
        service.export_progress.connect(self._on_export_progress)
        service.export_finished.connect(self._on_export_finished)
        service.export_failed.connect(self._on_export_failed)
        service.export_cancelled.connect(self._on_export_cancelled)

    def export_folder(self) -> str:
        """Where the Save image dialogs open (see :meth:`_export_folder`)."""
        return self._export_folder()

    def _export_folder(self) -> str:
        """Where Save image and Save turntable open: the folder of the last export, else the user's pictures
        (or documents, or home) folder, never the data's folder."""
        return str(self._settings.value("files/last_export_folder", "") or default_export_folder())

    def windowed_image(self) -> np.ndarray | None:
        """The current frame as 8-bit grey levels, windowed and inverted as shown."""
        frame = self._scheduler.frame
        if frame is None:
            return None
        d = self._model.display
        return window_to_uint8(frame.image, d.window, d.invert)

    def ask_patient_name(self) -> str | None:
        """The patient name for a DICOM export of a non-DICOM volume ('' = anonymous), or None: cancelled."""
        text, ok = QInputDialog.getText(
            self._parent,
            "DICOM export",
            "This volume is not from DICOM: whose images are these?\n"
            "Patient name (Family^Given), or leave empty for an anonymous export:",
            QLineEdit.EchoMode.Normal,
            "",
        )
        return text.strip() if ok else None

    @property
    def resolution(self) -> str:
        """The chosen key of EXPORT_RESOLUTIONS (remembered)."""
        key = str(self._settings.value("export/resolution", "auto"))
        return key if key in EXPORT_RESOLUTIONS else "auto"

    def set_resolution(self, key: str) -> None:
        self._settings.setValue("export/resolution", key if key in EXPORT_RESOLUTIONS else "auto")

    def resolution_menu(self, parent: QWidget) -> QMenu:
        """File > Export resolution: one checked choice of EXPORT_RESOLUTIONS."""
        menu = QMenu("Export &resolution", parent)
        group = QActionGroup(menu)
        for key, (text, _) in EXPORT_RESOLUTIONS.items():
            act = menu.addAction(text)
            act.setCheckable(True)
            act.setChecked(key == self.resolution)
            act.setData(key)
            group.addAction(act)
            act.triggered.connect(lambda _=False, k=key: self.set_resolution(k))
        return menu

    def _chosen_pixel_size(self) -> float | None:
        divisor, info = EXPORT_RESOLUTIONS[self.resolution][1], self._model.info
        return None if divisor is None or info is None else float(min(info.spacing)) / divisor

    def visible_region(self, pixel_size: float | None = None) -> ExportRegion | None:
        """The part of the current frame's image plane visible on the canvas and its export pixels (default:
        the finest voxel spacing, or the screen's pixels where finer; ``pixel_size`` mm when given)."""
        frame, info, canvas = self._scheduler.frame, self._model.info, self._scheduler.canvas
        if frame is None or info is None:
            return None
        rect = canvas.image_rect()
        data = float(pixel_size) if pixel_size else float(min(info.spacing))
        return visible_region(
            (canvas.width(), canvas.height()),
            (rect.left(), rect.top(), rect.width()),
            frame.geometry,
            data,
            float(canvas.devicePixelRatio()),
            at_least_screen=not pixel_size,
        )

    @property
    def annotate(self) -> bool:
        """Whether PNG exports get burned-in annotations (File > Burn in annotations; remembered)."""
        return str(self._settings.value("export/annotate", "false")).lower() == "true"

    def set_annotate(self, on: bool) -> None:
        self._settings.setValue("export/annotate", "true" if on else "false")

    def _annotations(self, region: ExportRegion, shown, info) -> tuple[np.ndarray, dict]:
        """The burned-in layer of a PNG export of ``region`` (letters, scale bar, transfer function, window)."""
        name, scale = self._panels.window_unit()
        lo, hi = (v / scale for v in self._model.display.window)
        units = f" {info.units}" if info.units else ""
        text = f"{self._model.transfer.describe()}{units} · window {lo:.4g}–{hi:.4g} {name}"
        return annotation_overlay(region.shape, shown.rotation, info.orientation_known, region.pixel_size, text)

    def export_image(
        self,
        path: str,
        overwrite: bool = False,
        patient_name: str | None = None,
        pixel_size: float | None = None,
        annotate: bool | None = None,
    ) -> bool:
        """Start writing the region visible on the canvas (type from the extension) and ``path.json``; asks
        before replacing files. True: the export was started (in the render thread, with a progress dialog;
        the service's ``export_finished`` says when the files are there).

        A DICOM export of a non-DICOM volume asks for the patient's name unless ``patient_name`` is given."""
        start = self._export_region(pixel_size)
        if start is None:
            return False
        frame, info, region = start
        if path.lower().endswith(".dcm") and info.dicom is None and patient_name is None:
            patient_name = self.ask_patient_name()
            if patient_name is None:
                self._status("Not saved: the DICOM export was cancelled.", 5000)
                return False
        if not self._may_write(path, overwrite):
            return False
        display, estimate, shown = self._model.display, self._panels.estimate, frame.geometry
        name = patient_name or ""
        annotate = self.annotate if annotate is None else annotate
        layer = self._annotations(region, shown, info) if annotate and path.lower().endswith(".png") else None

        def write(out, exact: bool) -> list:  # in the render thread, once the export's frame is rendered
            record = dict(region.to_dict(shown), exact=bool(exact))
            return export_frame(path, out, info, display, None if exact else estimate, name, record, layer)

        self._start_export(path, frame, region, write)
        return True

    def export_effects(
        self,
        path: str,
        effects: Effects,
        write_for: Callable[[ExportRegion, ImageGeometry], Callable[[Any, bool], list]],
        overwrite: bool = False,
        pixel_size: float | None = None,
    ) -> bool:
        """Start an export of the visible region with ``effects`` (colour classes, depth cue, shading) as
        :meth:`export_image` does for the grey image: at the chosen export resolution, in the render thread,
        every transfer function settled (exact) when refinement is on, with the progress dialog and Cancel.
        ``write_for(region, shown geometry)`` gives the ``write(frame, exact)`` run in the render thread with
        the region's EffectsFrame (it replaces the files: this asks first). True: the export was started.

        The shading's relief stays the one shown in mm (so the export looks as the screen does): its pixel sizes
        are scaled to the export's pixels (at most 50 of them, the most Effects takes)."""
        start = self._export_region(pixel_size)
        if start is None or not self._may_write(path, overwrite):
            return False
        frame, _info, region = start
        effects = effects_at(effects, frame.geometry.pixel_size, region.pixel_size)
        self._start_export(path, frame, region, write_for(region, frame.geometry), effects)
        return True

    def _export_region(self, pixel_size: float | None) -> tuple[Any, Any, ExportRegion] | None:
        """(shown frame, volume info, region to export) or None, the user told why (nothing shown, an export
        running, nothing visible)."""
        frame, info = self._scheduler.frame, self._model.info
        if frame is None or info is None:
            self._show_error("Save image", "There is no image to save yet.")
            return None
        if self._service.exporting or self.progress_dialog is not None:
            self._status("Not saved: an export is being rendered; wait for it or cancel it.", 5000)
            return None
        region = self.visible_region(pixel_size or self._chosen_pixel_size())
        if region is None:
            self._show_error(
                "Save image", "No part of the image is visible: zoom or pan it into view (or press Fit) and save again."
            )
            return None
        return frame, info, region

    def _may_write(self, path: str, overwrite: bool) -> bool:
        """Whether ``path`` and its sidecar may be written: replacing existing ones is asked first (unless
        ``overwrite``), a folder that cannot take them is named."""
        existing = [p for p in export_paths(path) if p.exists()]
        if existing and not overwrite and not self._confirm_overwrite(existing):
            self._status("Not saved: the files exist.", 5000)
            return False
        problem = target_problem(path)
        if problem is not None:
            self._show_error("Save image", f"Could not save {os.path.basename(path)}: {problem}")
            return False
        return True

    def _start_export(
        self,
        path: str,
        frame: Any,
        region: ExportRegion,
        write: Callable[[Any, bool], list],
        effects: Effects | None = None,
    ) -> None:
        """Hand the export of ``region`` of the shown ``frame`` to the render thread, with its progress dialog."""
        shown = frame.geometry
        job = ExportJob(
            path,
            shown.rotation,
            region.geometry(shown).centre,
            region.pixel_size,
            region.shape,
            frame.transfer,
            write,
            frame.antialiased,
            refine=self._scheduler.refine_enabled,
            effects=effects,
        )
        self.last_region = region
        rows, cols = region.shape
        self.open_progress(
            "Save image",
            f"Rendering the export ({cols} x {rows} pixels of {region.pixel_size:.3g} mm)…",
            100,
            self._service.cancel_export,
        )
        self._status("Rendering the export…", 0)
        self._service.render_export(job)

    def _on_export_progress(self, fraction: float, message: str) -> None:
        dialog = self.progress_dialog
        if dialog is not None:  # a modal dialog's setValue processes events: the export may finish in there
            dialog.setLabelText(f"Rendering the export: {message}…")
            dialog.setValue(int(round(100 * fraction)))

    def _on_export_finished(self, written: list) -> None:
        self._close_progress()
        self._settings.setValue("files/last_export_folder", str(Path(written[0]).parent))
        region, note = self.last_region, ""
        if region is not None and region.capped:
            note = (
                f" (capped at {MAX_EXPORT_SIDE} pixels per side: {region.pixel_size:.3g} mm pixels instead of "
                f"{region.wanted:.3g} mm; zoom in to export finer)"
            )
        self._saved_message = f"Saved {written[0]} and {Path(written[1]).name}{note}"
        self._hold(self._saved_message, 8000)

    def _repeat_saved_message(self, _frame: object) -> None:
        """The redraw after an export ends in a 'refined' notice; the saved message is what the user asked for."""
        if self._saved_message:
            self._hold(self._saved_message, 8000)
            self._saved_message = ""

    def _on_export_failed(self, message: str) -> None:
        self._close_progress()
        self._show_error("Save image", f"Could not save the image: {message}")

    def _on_export_cancelled(self) -> None:
        self._close_progress()
        self._status("Not saved: the export was cancelled.", 5000)

    def _confirm_overwrite(self, paths: list[Path]) -> bool:
        names = "\n".join(str(p) for p in paths)
        answer = QMessageBox.question(
            self._parent,
            "Replace files?",
            f"These files exist:\n{names}\n\nReplace them?",
            QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
            QMessageBox.StandardButton.No,
        )
        return answer == QMessageBox.StandardButton.Yes

    def save_dialog(self) -> None:
        if self.effects_save is not None and self.effects_save():  # colour classes, depth cue or shading shown
            return
        info = self._model.info
        if self._scheduler.frame is None or info is None:
            return
        # "dicomdirtests · SmartScore - Gated 0.5 sec" -> "dicomdirtests_SmartScore_-_Gated_0_5_sec"
        bare = re.sub(r"\.(nii\.gz|[A-Za-z]{2,5})$", "", Path(info.name).name)  # head.nii.gz -> head
        stem = re.sub(r"[^\w\-]+", "_", bare).strip("_")
        stem = stem or "fvr"
        tf = self._model.transfer
        suggestion = os.path.join(self._export_folder(), f"{stem}_{tf.mode}_{tf.lo:g}.png")
        path, chosen = QFileDialog.getSaveFileName(self._parent, "Save image", suggestion, ";;".join(EXPORT_FILTERS))
        if not path:
            return
        try:
            final = settle_extension(path, EXPORT_SUFFIXES, EXPORT_FILTERS.get(chosen, ".png"))
        except ValueError as exc:  # e.g. a.jpg: not offered (and never silently a.jpg.png)
            self._show_error("Save image", str(exc))
            return
        # the dialog asked about replacing the very name it returned (if that existed), and the image's sidecar
        # goes with it; any other existing file (the name with the extension added, a lone sidecar) is asked here
        confirmed = final == path and Path(final).exists()
        existing = [] if confirmed else [p for p in export_paths(final) if p.exists()]
        if existing and not self._confirm_overwrite(existing):
            self._status("Not saved: the files exist.", 5000)
            return
        self.export_image(final, overwrite=True)

    def copy_image(self) -> None:
        image = self.windowed_image()
        if image is None:
            return
        rows, cols = image.shape
        qimage = QImage(np.ascontiguousarray(image).data, cols, rows, cols, QImage.Format.Format_Grayscale8).copy()
        QGuiApplication.clipboard().setImage(qimage)
        self._status("Image copied to the clipboard", 3000)

    def _close_progress(self) -> None:
        if self.progress_dialog is not None:
            self.progress_dialog.canceled.disconnect()
            self.progress_dialog.close()
            self.progress_dialog = None
        self._scheduler.redraw()  # the turntable replaced the renderer's cached view
