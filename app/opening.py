"""OpenController: opening files, DICOM folders, raw files and the phantom in the background, the questions a
load can raise (which series, the raw layout, a smaller version of a volume too large) and rebuilding spectra."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np
from PySide6.QtCore import QObject, QSettings, Qt
from PySide6.QtWidgets import QFileDialog, QInputDialog, QMessageBox, QWidget

from fvr_core.io import guess_raw_params
from fvr_core.renderer import MemoryChoice

from .controls import ControlsPanel
from .dialogs import RawImportDialog
from .install import VolumeInstaller
from .jobs import PrepareJob
from .loading import RAW_SUFFIXES, VOLUME_PATTERNS
from .model import ViewModel
from .scheduler import RenderScheduler
from .service import RenderService

__all__ = ["OpenController", "ordinal"]


def ordinal(n: int) -> str:
    """``2`` -> ``'2nd'``, ``3`` -> ``'3rd'``, ``11`` -> ``'11th'`` (as the loader's messages write it)."""
    n = int(n)
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


class OpenController(QObject):
    """The ways in: every one becomes a PrepareJob for the render service (the current view stays usable)."""

    def __init__(
        self,
        parent_widget: QWidget,
        model: ViewModel,
        service: RenderService,
        scheduler: RenderScheduler,
        installer: VolumeInstaller,
        controls: ControlsPanel,
        settings: QSettings,
        scripted: bool,
        show_error: Callable[..., None],
        status: Callable[[str, int], None],
    ) -> None:
        super().__init__(parent_widget)
        self._parent, self._model, self._service, self._scheduler = parent_widget, model, service, scheduler
        self._installer, self._controls, self._settings, self._scripted = installer, controls, settings, scripted
        self._show_error, self._status = show_error, status
        service.series_choice_needed.connect(self._on_series_choice_needed)
        service.raw_params_needed.connect(self._on_raw_params_needed)
        service.too_large.connect(self._on_too_large)
        controls.rebuild_requested.connect(self.rebuild)

    # ------------------------------------------------------------------------------------------ opening
    def open_path(
        self,
        path: str,
        raw: Any | None = None,
        series_uid: str | None = None,
        downsample: int = 1,
        spacing: tuple[float, float, float] | None = None,
        crop_mm: Any | None = None,
        crop_check: dict | None = None,
    ) -> None:
        """Load a file or folder in the background (the current view stays usable); ``crop_mm`` and
        ``crop_check``: a remembered crop (Open recent), dropped with a note if it no longer fits the file."""
        path = os.path.abspath(os.path.expanduser(path))
        if raw is None and series_uid is None and not self._scripted and self._raw_dialog_first(path):
            self.import_raw_dialog(path, spacing)
            return
        self._open(
            PrepareJob(
                path,
                raw=raw,
                series_uid=series_uid,
                downsample=downsample,
                spacing=spacing,
                crop_mm=crop_mm,
                crop_check=crop_check,
                label=os.path.basename(path.rstrip(os.sep)),
            )
        )
        if not self._scripted:
            self._settings.setValue("files/last_folder", os.path.dirname(path) if os.path.isfile(path) else path)

    @staticmethod
    def _raw_dialog_first(path: str) -> bool:
        """Whether opening ``path`` shows the raw dialog at once instead of asking the loader first.

        Only for a raw-named file that is empty (the dialog says so), whose name gives its layout (the dialog
        shows the guess to confirm), or an ``.img`` without an Analyze ``.hdr`` beside it (the loader would take
        it for NIfTI). Every other file goes to the loader, which knows when a file is the data file of a header
        next to it (``HeadMRVolume.raw`` beside ``HeadMRVolume.mhd``: it says to open that) and asks for raw
        parameters (then the dialog opens) only for a real headerless file.
        """
        low = path.lower()
        if not low.endswith(RAW_SUFFIXES) or not os.path.isfile(path):
            return False
        try:
            if os.path.getsize(path) == 0:
                return True
        except OSError:
            return False
        if low.endswith(".img"):
            stem = os.path.splitext(path)[0]
            return not any(os.path.exists(stem + ext) for ext in (".hdr", ".HDR"))
        try:
            return guess_raw_params(path) is not None
        except Exception:
            return False

    def open_volume(self, volume: Any, label: str = "") -> None:
        """Show an in-memory Volume (or a callable returning one, run in the background)."""
        self._open(PrepareJob(volume, label=label or getattr(volume, "name", "volume")))

    def open_phantom(self, shape: tuple[int, int, int] | None = None) -> None:
        """Open the built-in CT head phantom (optionally at a reduced shape)."""
        from fvr_core.phantom import head_phantom

        if shape is None:
            self.open_volume(head_phantom, "sample head phantom")
        else:
            extent = np.array([192.0, 192.0, 210.0])
            spacing = tuple(float(s) for s in extent / np.asarray(shape))
            self.open_volume(lambda: head_phantom(shape, spacing), "sample head phantom")

    def _open(self, job: PrepareJob) -> None:
        """A new volume (not a rebuild): the spectra settings of the panel, the view of the volume's own."""
        self._installer.keep_rotation = False
        self._service.open(
            job.again(
                basis=str(self._controls.basis.currentData()),
                n_spectra=int(self._controls.terms.value()) + 1,
                image_size=self._scheduler.build_size(),
            )
        )

    def open_dialog(self) -> None:
        patterns = " ".join(VOLUME_PATTERNS)
        path, _ = QFileDialog.getOpenFileName(
            self._parent, "Open volume", self.last_folder(), f"Volumes ({patterns});;All files (*)"
        )
        if path:
            self.open_path(path)

    def open_folder_dialog(self) -> None:
        path = QFileDialog.getExistingDirectory(self._parent, "Open DICOM folder", self.last_folder())
        if path:
            self.open_path(path)

    def import_raw_dialog(self, path: str | None = None, spacing: tuple[float, float, float] | None = None) -> None:
        """Ask for a headerless file's layout (prefilled from its name and size; ``spacing``, when given, fills
        the voxel size) and open it."""
        if path is None:
            path, _ = QFileDialog.getOpenFileName(
                self._parent, "Import raw volume", self.last_folder(), "All files (*)"
            )
            if not path:
                return
        try:
            empty = os.path.getsize(path) == 0
        except OSError:
            empty = False
        if empty:
            self._show_error(
                "Import raw",
                f"{os.path.basename(path)}: the file is empty (0 bytes); there is no volume in it to import",
            )
            return
        dialog = RawImportDialog(path, self._parent)
        if spacing is not None:
            dialog.set_spacing(spacing)
        if dialog.exec() == RawImportDialog.DialogCode.Accepted:
            self.open_path(path, raw=dialog.params())

    def last_folder(self) -> str:
        return str(self._settings.value("files/last_folder", os.path.expanduser("~")))

    def rebuild(self, basis: str, n_spectra: int) -> None:
        """Build other spectra of the volume shown (the same file, raw layout, series, downsample, spacing)."""
        info = self._model.info
        if info is None:
            return
        job = self._installer.loaded_job
        if job is None or job.source is None:
            self._show_error("Rebuild spectra", "This volume cannot be reloaded; open it again.")
            return
        self._installer.keep_rotation = True
        self._service.open(
            job.again(
                basis=basis, n_spectra=n_spectra, image_size=self._scheduler.build_size(), label=job.label or info.name
            )
        )

    def crop(self, bounds_mm: Any, refit: bool = True) -> None:
        """Build the spectra of the voxels inside the world box ``bounds_mm`` ((3, 2) LPS mm; None: the whole
        volume) of the volume shown, in the background; the current spectra render until they are ready.
        ``refit``: zoom to fit the crop once installed (else the framing stays: an undone crop's is restored)."""
        info = self._model.info
        job = self._installer.loaded_job
        if info is None or job is None or job.source is None:
            self._show_error("Crop", "This volume cannot be reloaded to crop it; open it again.")
            return
        self._installer.keep_rotation = True
        self._installer.refit = refit  # the crop's centre is the image's: the object is fitted again
        crop = None if bounds_mm is None else tuple(tuple(float(v) for v in row) for row in np.asarray(bounds_mm))
        self._service.open(
            job.again(
                crop_mm=crop,
                crop_check=None,  # asked for now: a box that does not fit is an error, not a stale memory
                basis=info.basis,
                n_spectra=info.n_spectra,
                image_size=self._scheduler.build_size(),
                label=job.label or info.name,
            )
        )

    # -------------------------------------------------------------------------- questions of a load
    def _on_series_choice_needed(self, job: PrepareJob, exc: Any) -> None:
        series = [s for s in getattr(exc, "series", []) if not getattr(s, "problem", "")] or list(
            getattr(exc, "series", [])
        )
        if not series or self._scripted:
            self._show_error("Several DICOM series", str(exc))
            return
        labels = [getattr(s, "label", str(s)) for s in series]
        label, ok = QInputDialog.getItem(
            self._parent, "Choose a DICOM series", "The folder holds several series:", labels, 0, False
        )
        if ok:
            self.open_path(str(job.source), series_uid=series[labels.index(label)].uid, spacing=job.spacing)

    def _on_too_large(self, job: PrepareJob, exc: Any) -> None:
        """The volume or its spectra would not fit: offer the choices that do, as buttons.

        The renderer's NotEnoughMemoryError lists them (fewer spectra, a downsample factor, no exact edges,
        each with its size); the loader's VolumeTooLargeError names a downsample factor
        (``suggested_downsample``, None when only a crop helps). Factors count from what this job loaded, so
        they multiply ``job.downsample``.
        """
        choices = list(getattr(exc, "choices", ()))
        if not choices and getattr(exc, "suggested_downsample", None):
            relative = max(2, int(exc.suggested_downsample))
            factor = job.downsample * relative
            choices = [
                MemoryChoice(f"downsample by {factor} (every {ordinal(factor)} voxel)", {"downsample": relative}, 0)
            ]
        if self._scripted or not choices:
            self._show_error("Not enough memory", str(exc))
            return
        box = QMessageBox(
            QMessageBox.Warning,
            "Not enough memory",
            f"{exc}\n\nOpen it with one of these changes?",
            QMessageBox.Cancel,
            self._parent,
        )
        box.setObjectName("memory_choices")
        buttons = {box.addButton(c.label[0].upper() + c.label[1:], QMessageBox.AcceptRole): c for c in choices}
        box.setDefaultButton(next(iter(buttons)))
        box.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        box.buttonClicked.connect(lambda button: self._on_memory_choice(job, buttons.get(button)))
        box.open()  # window-modal, without a nested event loop: rendering and the tests go on

    def _on_memory_choice(self, job: PrepareJob, chosen: MemoryChoice | None) -> None:
        if chosen is None:
            return
        changes = dict(chosen.changes)
        if "downsample" in changes:
            self.open_path(
                str(job.source),
                raw=job.raw,
                series_uid=job.series_uid,
                downsample=job.downsample * int(changes["downsample"]),
                spacing=job.spacing,
            )
        else:
            self._service.open(job.again(**changes))

    def _on_raw_params_needed(self, job: PrepareJob, exc: Any) -> None:
        if self._scripted or job.path is None or not os.path.isfile(job.path):
            self._show_error("Headerless file", str(exc))
            return
        if getattr(exc, "header", None) is not None:  # a header beside the file describes it: open that instead
            self._show_error("Open the header instead", str(exc))
            return
        self._status(str(exc), 8000)
        self.import_raw_dialog(job.path, job.spacing)
