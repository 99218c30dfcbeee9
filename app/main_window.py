"""MainWindow: owns the view state, connects the canvas, trackball, panels and render service (all in __init__)."""

from __future__ import annotations

import gc
import json
import math
import os
import re
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
from PySide6.QtCore import QEvent, QObject, QPoint, QSettings, Qt, QTimer, Signal
from PySide6.QtGui import (
    QAction,
    QCloseEvent,
    QDragEnterEvent,
    QDropEvent,
    QGuiApplication,
    QImage,
    QKeyEvent,
    QKeySequence,
    QPainter,
    QPixmap,
)
from PySide6.QtWidgets import (
    QApplication,
    QDockWidget,
    QFileDialog,
    QInputDialog,
    QLabel,
    QMainWindow,
    QMessageBox,
    QProgressBar,
    QProgressDialog,
    QPushButton,
    QScrollArea,
    QToolBar,
    QWidget,
)

from fvr_core import Frame, TransferFunction, default_threshold, kept_fraction, named_view
from fvr_core._recent import remember
from fvr_core._text import ordinal  # the loader's messages use the same words
from fvr_core.renderer import MemoryChoice

from .canvas import ImageCanvas, embed_canvas
from .controls import ControlsPanel
from .dialogs import SHORTCUTS_HELP, RawImportDialog, TurntableDialog
from .export import EXPORT_FILTERS, EXPORT_SUFFIXES, export_frame, export_paths, settle_extension, target_problem
from .histogram import HistogramPanel
from .loading import VOLUME_PATTERNS, have_io, io_module
from .state import ViewState
from .trackball import Trackball, WindowLevelDrag
from .worker import PrepareJob, RenderService, TurntableJob, VolumeInfo, auto_window, window_to_uint8

__all__ = ["MainWindow", "default_transfer", "VIEW_KEYS"]

#: named views with their keyboard shortcuts
VIEW_KEYS = (("anterior", "1"), ("posterior", "2"), ("left", "3"), ("right", "4"), ("superior", "5"),
             ("inferior", "6"))
SETTLE_MS = 100  # final quality this long after the last drag event
REFINE_MS = 500  # refine the transfer function this long after the view settled
PANEL_MS = 100  # side panels follow frames at most this often
ESTIMATE_MS = 150  # error estimates during a drag at most this often
MAX_RECENT = 10
RAW_SUFFIXES = (".raw", ".img", ".bin", ".dat", ".vol")


def default_transfer(info: VolumeInfo) -> TransferFunction:
    """The transfer function a volume opens with: ``fvr_core.default_threshold`` (as ``fvr render``)."""
    return TransferFunction.threshold(default_threshold(info.values, info.hist, info.floor, info.units))


_frozen = False


def _freeze_startup_objects() -> None:
    """Once per process: the start-up's objects (imports of numba, VTK, Qt: hundreds of thousands) are never
    garbage, but every full collection walks them, 0.35-0.4 s holding the GIL on a worker thread while the head
    was prepared (a frozen GUI). Moved to the permanent generation (``gc.freeze``) after a collection, they are
    skipped; what is made later is collected as before."""
    global _frozen
    if not _frozen:
        _frozen = True
        gc.collect()
        gc.freeze()


class MainWindow(QMainWindow):
    """The viewer window. It owns the ViewState; every widget shows it and every edit goes through it.

    Parameters
    ----------
    scripted : bool
        Batch mode (``--screenshot``/``--quit``): a fixed size, no restored geometry and no dialogs.

    Signals
    -------
    frame_displayed(object)
        A Frame was handed to the canvas.
    view_settled(object)
        A final-quality Frame of the current state is shown and nothing more is coming (with refinement on:
        the refined frame, or the final one if refinement is impossible).
    volume_loaded(object)
        VolumeInfo of a newly installed volume.
    error_shown(str)
        An error message was shown to the user (also in the status bar).
    warning_shown(str)
        A warning was shown (the volume opened, but the loader repaired or assumed something).
    """

    frame_displayed = Signal(object)
    view_settled = Signal(object)
    volume_loaded = Signal(object)
    error_shown = Signal(str)
    warning_shown = Signal(str)

    def __init__(self, scripted: bool = False, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("FVR viewer")
        self.setAcceptDrops(True)
        self._scripted = scripted
        self._settings = QSettings()
        self.state = ViewState(self)
        self.service = RenderService(self)
        self.canvas = ImageCanvas()
        self.trackball = Trackball(self.canvas, self.state)
        self.window_level = WindowLevelDrag(self.canvas, self.state)  # after the trackball: it sees Ctrl+left first
        self.canvas.installEventFilter(self)  # last: a press on the image first ends typing in a side-panel box
        self.controls = ControlsPanel()
        self.histogram = HistogramPanel()
        self.info: VolumeInfo | None = None
        self.frame: Frame | None = None
        self.estimate: dict | None = None
        self.last_error = ""
        self._last_request_key: tuple[str, bytes] | None = None
        self._keep_rotation_on_load = False
        self._pending_state: dict | None = None  # transfer / view to apply to the next volume (launcher)
        self._current_job: PrepareJob | None = None
        self._loaded_job: PrepareJob | None = None  # the load of the volume shown: a rebuild repeats it
        self._started_jobs: dict[int, PrepareJob] = {}
        self._message_boxes: list[QMessageBox] = []
        self._turntable_dialog: QProgressDialog | None = None
        # batch runs are reproducible: they ignore the remembered resolution and refinement choice
        # 0: "auto", the data's resolution up to the screen's (see render_size); batch runs keep 256 pixels
        self.image_size = 256 if scripted else int(self._settings.value("render/image_size", 0))
        self.refine_enabled = scripted or str(self._settings.value("render/refine", "true")).lower() == "true"
        self.antialias = not scripted and str(self._settings.value("render/antialias", "false")).lower() == "true"

        # the GL canvas is a window of its own inside a container widget (see canvas.py for why)
        self.canvas_container = embed_canvas(self.canvas, self)
        self.setCentralWidget(self.canvas_container)
        self._build_docks()
        self._build_status_bar()
        self._build_actions()
        self._settle_timer = QTimer(self, singleShot=True, interval=SETTLE_MS)
        self._refine_timer = QTimer(self, singleShot=True, interval=REFINE_MS)
        # side panels (histogram weight, error estimate, window numbers) repaint together with a frame, at most
        # every PANEL_MS, so one window flush serves them all (each flush is costly with software OpenGL)
        self._panel_timer = QTimer(self, singleShot=True, interval=PANEL_MS)
        self._panel_timer.timeout.connect(self._refresh_panels)
        self._panels_refreshed_at = 0.0
        self._pending_weight: tuple[np.ndarray, np.ndarray] | None = None
        self._panels_dirty = False
        self._last_estimate_request = 0.0

        # ---- state -> views and rendering
        self.state.rotation_changed.connect(self._on_rotation_changed)
        self.state.rotation_change_finished.connect(self._on_rotation_change_finished)
        self.state.transfer_changed.connect(self._on_transfer_changed)
        self.state.transfer_change_finished.connect(self._on_transfer_change_finished)
        self.state.display_changed.connect(self._on_display_changed)
        self._settle_timer.timeout.connect(lambda: self._request_render("final"))
        self._refine_timer.timeout.connect(self._on_refine_due)
        # ---- user edits -> state
        self.controls.transfer_changed.connect(lambda tf: self.state.set_transfer(tf, finished=False))
        self.controls.transfer_change_finished.connect(lambda tf: self.state.set_transfer(tf, finished=True))
        self.controls.display_edited.connect(lambda d: self.state.set_display(**d))
        self.controls.auto_window_requested.connect(self.fit_window)
        self.controls.notice.connect(lambda message: self.statusBar().showMessage(message, 8000))
        self.controls.rebuild_requested.connect(self._on_rebuild_requested)
        self.histogram.threshold_changed.connect(lambda v: self._on_histogram_line(v, None, False))
        self.histogram.threshold_change_finished.connect(lambda v: self._on_histogram_line(v, None, True))
        self.histogram.window_hi_changed.connect(lambda v: self._on_histogram_line(None, v, False))
        self.histogram.window_hi_change_finished.connect(lambda v: self._on_histogram_line(None, v, True))
        self.canvas.cursor_moved.connect(self._on_cursor_moved)
        self.canvas.gl_failed.connect(lambda msg: self.show_error("OpenGL", msg))
        self.canvas.files_dropped.connect(lambda paths: self.open_path(paths[0]))
        self.canvas.zoom_finished.connect(self._on_zoom_finished)
        # ---- render service -> views
        self.service.frame_ready.connect(self._on_frame_ready)
        self.service.render_failed.connect(self._on_render_failed)
        self.service.diagnostics_ready.connect(self._on_diagnostics_ready)
        self.service.volume_changed.connect(self._on_volume_changed)
        self.service.volume_released.connect(self._on_volume_released)
        self.service.prepare_started.connect(self._on_prepare_started)
        self.service.prepare_progress.connect(self._on_prepare_progress)
        self.service.prepare_failed.connect(self._on_prepare_failed)
        self.service.prepare_cancelled.connect(self._on_prepare_cancelled)
        self.service.series_choice_needed.connect(self._on_series_choice_needed)
        self.service.raw_params_needed.connect(self._on_raw_params_needed)
        self.service.too_large.connect(self._on_too_large)
        self.service.turntable_progress.connect(self._on_turntable_progress)
        self.service.turntable_finished.connect(self._on_turntable_finished)
        self.service.turntable_failed.connect(self._on_turntable_failed)

        self.controls.set_transfer(self.state.transfer)
        self.controls.set_display(self.state.display)
        self._restore_window()
        self._update_actions()
        _freeze_startup_objects()

    # =============================================================================== construction
    def _build_docks(self) -> None:
        scroll = QScrollArea()
        scroll.setWidget(self.controls)
        scroll.setWidgetResizable(True)
        scroll.setMinimumWidth(330)
        right = QDockWidget("Controls", self)
        right.setObjectName("controls_dock")
        right.setWidget(scroll)
        right.setFeatures(QDockWidget.DockWidgetFeature.DockWidgetMovable
                          | QDockWidget.DockWidgetFeature.DockWidgetFloatable)
        self.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, right)
        bottom = QDockWidget("Histogram and weight", self)
        bottom.setObjectName("histogram_dock")
        bottom.setWidget(self.histogram)
        bottom.setFeatures(right.features())
        self.addDockWidget(Qt.DockWidgetArea.BottomDockWidgetArea, bottom)
        self.resizeDocks([bottom], [210], Qt.Orientation.Vertical)
        self._docks = (right, bottom)

    def _build_status_bar(self) -> None:
        bar = self.statusBar()
        self.cursor_label = QLabel("")
        self.cursor_label.setMinimumWidth(380)
        self.cursor_label.setToolTip("Pixel under the cursor: line integral and world position (LPS, mm) on the "
                                     "image plane through the volume centre")
        self.progress = QProgressBar()
        self.progress.setRange(0, 1000)
        self.progress.setMaximumWidth(220)
        self.progress.setTextVisible(False)
        self.progress_label = QLabel("")
        self.progress_label.setFixedWidth(240)  # a label that changes width would relayout the whole window
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setToolTip("Stop loading / building spectra (Esc); the current view stays")
        self.cancel_button.clicked.connect(self.cancel_prepare)
        for w in (self.progress_label, self.progress, self.cancel_button):
            bar.addPermanentWidget(w)
            w.hide()
        bar.addPermanentWidget(self.cursor_label)

    def _action(self, text: str, slot: Callable[[], Any], shortcut: Any = None, tip: str = "",
                checkable: bool = False) -> QAction:
        act = QAction(text, self)
        if shortcut is not None:
            act.setShortcut(QKeySequence(shortcut))
        if tip:
            act.setStatusTip(tip)
            act.setToolTip(f"{tip} ({act.shortcut().toString()})" if shortcut else tip)
        act.setCheckable(checkable)
        act.triggered.connect(lambda checked=False: slot())
        self.addAction(act)
        return act

    def _build_actions(self) -> None:
        K = QKeySequence.StandardKey
        self.act_open = self._action("&Open…", self.open_dialog, K.Open, "Open a volume file")
        self.act_open_dir = self._action("Open DICOM &folder…", self.open_folder_dialog, "Ctrl+Shift+O",
                                         "Open a folder holding a DICOM series")
        self.act_raw = self._action("Import &raw…", self.import_raw_dialog, None,
                                    "Open a headerless raw file with a given shape and type")
        self.act_phantom = self._action("Open sample &phantom", self.open_phantom, None,
                                        "The built-in CT head phantom")
        self.act_save = self._action("&Save image…", self.save_dialog, K.Save,
                                     "Save the image as shown (PNG) or as data (16-bit TIFF, float32 .npy)")
        self.act_copy = self._action("&Copy image", self.copy_image, K.Copy, "Copy the image as shown")
        self.act_turntable = self._action("Export &turntable GIF…", self.turntable_dialog, None,
                                          "An animated turn around the vertical screen axis")
        self.act_quit = self._action("&Quit", self.close, K.Quit, "Close the viewer")
        self.view_actions = {}
        for name, key in VIEW_KEYS:
            self.view_actions[name] = self._action(name.capitalize(), lambda n=name: self.set_view(n), key,
                                                   f"Look at the patient from {name}")
        self.act_reset = self._action("&Reset view", self.reset_view, "R", "Anterior view, zoom to fit")
        self.act_fit = self._action("Zoom to &fit", self.zoom_to_fit, "F", "Fit the object to the view")
        self.act_zoom_in = self._action("Zoom &in", lambda: self.canvas.zoom_by(1.25), K.ZoomIn, "Zoom in")
        self.act_zoom_out = self._action("Zoom &out", lambda: self.canvas.zoom_by(0.8), K.ZoomOut, "Zoom out")
        # plain + and - (the keypad's too: Qt retries a keypad key without KeypadModifier) and = (+ unshifted)
        # as the help says; a focused line edit or spin box takes printable keys first (ShortcutOverride)
        self.act_zoom_in.setShortcuts([*QKeySequence.keyBindings(K.ZoomIn), QKeySequence("+"), QKeySequence("=")])
        self.act_zoom_out.setShortcuts([*QKeySequence.keyBindings(K.ZoomOut), QKeySequence("-")])
        self.act_invert = self._action("&Invert", lambda: self.state.set_display(invert=not self.state.display.invert),
                                       "I", "Dense material dark, like film", checkable=True)
        self.act_auto = self._action("&Auto window", self.fit_window, "A", "Fit the grey window to the image")
        self.act_roll_l = self._action("Roll 90° left", lambda: self.roll(-90.0), "Ctrl+Left",
                                       "Turn the image 90 degrees anticlockwise")
        self.act_roll_r = self._action("Roll 90° right", lambda: self.roll(90.0), "Ctrl+Right",
                                       "Turn the image 90 degrees clockwise")
        self.act_refine = self._action("Refine settled images (exact)", self._toggle_refine, None,
                                       "After the view settles, make the transfer function exact in the background",
                                       checkable=True)
        self.act_refine.setChecked(self.refine_enabled)
        self.act_antialias = self._action("Suppress &ringing", lambda: self.set_antialias(self.act_antialias.isChecked()),
                                          None, "Taper the image's spectrum so sharp edges do not ring (halos, "
                                          "negative values beside thin structures); a little softer",
                                          checkable=True)
        self.act_antialias.setChecked(self.antialias)
        self.act_mode = {}
        for i, (mode, text) in enumerate((("above", "Keep &above τ"), ("below", "Keep &below τ"),
                                          ("window", "&Window"))):
            self.act_mode[mode] = self._action(text, lambda m=mode: self.set_mode(m), f"Ctrl+{i + 1}",
                                               f"Transfer function: {text.replace('&', '')}")
        self._action("Threshold up", lambda: self.nudge_threshold(+1), "]", "Raise τ by one step")
        self._action("Threshold down", lambda: self.nudge_threshold(-1), "[", "Lower τ by one step")
        more_up = self._action("Threshold up more", lambda: self.nudge_threshold(+10), "Shift+]", "Raise τ by 10 steps")
        more_down = self._action("Threshold down more", lambda: self.nudge_threshold(-10), "Shift+[",
                                 "Lower τ by 10 steps")
        # a key press whose only reading is '{' / '}' (no Shift+[ candidate) reaches keyPressEvent: see there.
        # Not as extra shortcuts: where Qt offers both readings of one press, two matches would be ambiguous
        self._more_threshold_actions = (more_down, more_up)
        self._action("Cancel", self.cancel_prepare, "Esc", "Cancel loading")
        self.act_help = self._action("&Mouse and keys", self.show_help, K.HelpContents, "Mouse and keyboard help")
        self.act_about = self._action("&About", self.show_about)

        menu = self.menuBar()
        m_file = menu.addMenu("&File")
        for a in (self.act_open, self.act_open_dir, self.act_raw, self.act_phantom):
            m_file.addAction(a)
        self.recent_menu = m_file.addMenu("Open &recent")
        m_file.addSeparator()
        for a in (self.act_save, self.act_copy, self.act_turntable):
            m_file.addAction(a)
        m_file.addSeparator()
        m_file.addAction(self.act_quit)
        m_view = menu.addMenu("&View")
        for a in self.view_actions.values():
            m_view.addAction(a)
        m_view.addSeparator()
        for a in (self.act_reset, self.act_roll_l, self.act_roll_r, self.act_fit, self.act_zoom_in,
                  self.act_zoom_out):
            m_view.addAction(a)
        m_view.addSeparator()
        for a in (self.act_invert, self.act_auto):
            m_view.addAction(a)
        m_view.addSeparator()
        size_menu = m_view.addMenu("Image &resolution")
        for size in (0, 256, 384, 512, 768):
            label = "Auto: the data's resolution, up to the screen's" if size == 0 else f"{size} × {size}"
            act = QAction(label, self, checkable=True)
            act.setData(size)
            act.setChecked(size == self.image_size)
            act.triggered.connect(lambda _=False, s=size: self.set_image_size(s))
            size_menu.addAction(act)
        self._size_actions = size_menu.actions()
        m_view.addAction(self.act_refine)
        m_view.addAction(self.act_antialias)
        m_view.addSeparator()
        for dock in self._docks:
            m_view.addAction(dock.toggleViewAction())
        m_tf = menu.addMenu("&Transfer")
        for a in self.act_mode.values():
            m_tf.addAction(a)
        m_help = menu.addMenu("&Help")
        m_help.addAction(self.act_help)
        m_help.addAction(self.act_about)
        self._update_recent_menu()

        tb = QToolBar("Main", self)
        tb.setObjectName("main_toolbar")
        tb.addAction(self.act_open)
        tb.addAction(self.act_save)
        tb.addSeparator()
        for name, key in VIEW_KEYS:
            act = self.view_actions[name]
            act.setIconText(f"{name[:3].capitalize()}")
            tb.addAction(act)
        tb.addAction(self.act_reset)
        tb.addSeparator()
        tb.addAction(self.act_fit)
        tb.addAction(self.act_auto)
        tb.addAction(self.act_invert)
        self.addToolBar(Qt.ToolBarArea.TopToolBarArea, tb)

    def _restore_window(self) -> None:
        if self._scripted:
            self.resize(1360, 860)
            return
        geometry = self._settings.value("window/geometry")
        state = self._settings.value("window/state")
        if geometry is not None:
            self.restoreGeometry(geometry)
        else:
            self.resize(1360, 880)
        if state is not None:
            self.restoreState(state)

    def _update_actions(self) -> None:
        has = self.info is not None
        for a in (self.act_save, self.act_copy, self.act_turntable, self.act_reset, *self.view_actions.values(),
                  self.act_roll_l, self.act_roll_r):
            a.setEnabled(has)
        self.act_invert.setChecked(self.state.display.invert)
        self.act_raw.setEnabled(have_io())

    # =================================================================================== opening
    def open_path(self, path: str, raw: Any | None = None, series_uid: str | None = None,
                  downsample: int = 1, spacing: tuple[float, float, float] | None = None) -> None:
        """Load a file or folder in the background (the current view stays usable)."""
        path = os.path.abspath(os.path.expanduser(path))
        if raw is None and series_uid is None and not self._scripted and self._raw_dialog_first(path):
            self.import_raw_dialog(path, spacing)
            return
        self._keep_rotation_on_load = False
        self._open_job(PrepareJob(path, basis=self._basis_choice(), n_spectra=self._spectra_choice(),
                                  image_size=self._build_size(), raw=raw, series_uid=series_uid,
                                  downsample=downsample, spacing=spacing, label=os.path.basename(path.rstrip(os.sep))))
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
        io = io_module()
        try:
            return io is not None and io.guess_raw_params(path) is not None
        except Exception:  # noqa: BLE001 - a guess is optional
            return False

    def open_volume(self, volume: Any, label: str = "") -> None:
        """Show an in-memory Volume (or a callable returning one, run in the background)."""
        self._keep_rotation_on_load = False
        self._open_job(PrepareJob(volume, basis=self._basis_choice(), n_spectra=self._spectra_choice(),
                                  image_size=self._build_size(), label=label or getattr(volume, "name", "volume")))

    def open_phantom(self, shape: tuple[int, int, int] | None = None) -> None:
        """Open the built-in CT head phantom (optionally at a reduced shape)."""
        from fvr_core.phantom import head_phantom  # noqa: PLC0415

        if shape is None:
            self.open_volume(head_phantom, "sample head phantom")
        else:
            extent = np.array([192.0, 192.0, 210.0])
            spacing = tuple(float(s) for s in extent / np.asarray(shape))
            self.open_volume(lambda: head_phantom(shape, spacing), "sample head phantom")

    def _basis_choice(self) -> str:
        return str(self.controls.basis.currentData())

    def _spectra_choice(self) -> int:
        return int(self.controls.terms.value()) + 1

    def _open_job(self, job: PrepareJob) -> None:
        self.service.open(job)

    def open_dialog(self) -> None:
        patterns = " ".join(VOLUME_PATTERNS)
        path, _ = QFileDialog.getOpenFileName(self, "Open volume", self._last_folder(),
                                              f"Volumes ({patterns});;All files (*)")
        if path:
            self.open_path(path)

    def open_folder_dialog(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Open DICOM folder", self._last_folder())
        if path:
            self.open_path(path)

    def import_raw_dialog(self, path: str | None = None, spacing: tuple[float, float, float] | None = None) -> None:
        """Ask for a headerless file's layout (prefilled from its name and size; ``spacing``, when given, fills
        the voxel size) and open it."""
        if not have_io():
            self.show_error("Import raw", "Raw import needs the file loader (fvr_core.io), which is not installed.")
            return
        if path is None:
            path, _ = QFileDialog.getOpenFileName(self, "Import raw volume", self._last_folder(), "All files (*)")
            if not path:
                return
        try:
            empty = os.path.getsize(path) == 0
        except OSError:
            empty = False
        if empty:
            self.show_error("Import raw", f"{os.path.basename(path)}: the file is empty (0 bytes); there is no "
                                          "volume in it to import")
            return
        dialog = RawImportDialog(path, self)
        if spacing is not None:
            dialog.set_spacing(spacing)
        if dialog.exec() == RawImportDialog.DialogCode.Accepted:
            self.open_path(path, raw=dialog.params())

    def _last_folder(self) -> str:
        return str(self._settings.value("files/last_folder", os.path.expanduser("~")))

    def _add_recent(self, job: PrepareJob | None, info: VolumeInfo) -> None:
        """Remember how the volume shown was opened (path, and the raw layout, series, downsample and spacing
        it took), so Open recent reopens it the same way without asking again."""
        if self._scripted or not info.path:
            return
        entry: dict[str, Any] = {"path": info.path, "label": info.name}
        if job is not None and isinstance(job.source, str):
            entry["path"] = job.source
            if job.raw is not None:
                r = job.raw
                entry["raw"] = {"shape": list(r.shape), "dtype": r.dtype, "endian": r.endian,
                                "spacing": list(r.spacing), "offset": r.offset}
            if job.series_uid:
                entry["series_uid"] = job.series_uid
            if job.downsample != 1:
                entry["downsample"] = job.downsample
            if job.spacing is not None:
                entry["spacing"] = list(job.spacing)
        recent = [e for e in self._recent_entries() if (e["path"], e.get("series_uid")) !=
                  (entry["path"], entry.get("series_uid"))]
        recent.insert(0, entry)
        self._settings.setValue("files/recent", json.dumps(recent[:MAX_RECENT]))
        self._update_recent_menu()

    def _recent_entries(self) -> list[dict]:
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

    def _recent(self) -> list[str]:
        return [e["path"] for e in self._recent_entries()]

    def _open_recent(self, entry: dict) -> None:
        raw = None
        try:
            if "raw" in entry and have_io():
                raw = io_module().RawParams(tuple(entry["raw"]["shape"]), entry["raw"]["dtype"],
                                            entry["raw"]["endian"], tuple(entry["raw"]["spacing"]),
                                            int(entry["raw"]["offset"]))
            spacing = tuple(float(v) for v in entry["spacing"]) if "spacing" in entry else None
            downsample = int(entry.get("downsample", 1))
        except (KeyError, TypeError, ValueError) as exc:  # a damaged settings file: open it as new
            self.statusBar().showMessage(f"The remembered settings of {entry['path']} are unusable ({exc}); "
                                         "opening it afresh", 8000)
            raw, spacing, downsample = None, None, 1
        self.open_path(entry["path"], raw=raw, series_uid=entry.get("series_uid"), downsample=downsample,
                       spacing=spacing)  # type: ignore[arg-type]

    def _update_recent_menu(self) -> None:
        self.recent_menu.clear()
        recent = self._recent_entries()
        for i, entry in enumerate(recent):
            label = entry.get("label") or os.path.basename(entry["path"].rstrip(os.sep))
            act = self.recent_menu.addAction(f"&{(i + 1) % 10} {label}")
            act.setStatusTip(entry["path"])
            act.triggered.connect(lambda _=False, e=entry: self._open_recent(e))
        if recent:
            self.recent_menu.addSeparator()
            self.recent_menu.addAction("Clear list", lambda: (self._settings.setValue("files/recent", "[]"),
                                                              self._update_recent_menu()))
        self.recent_menu.setEnabled(bool(recent))

    def cancel_prepare(self) -> None:
        """Cancel loading or building spectra (the renderer's cancel callback sees the flag)."""
        if self.service.preparing is not None:
            self.service.cancel_prepare()
            self.progress_label.setText("cancelling…")

    def _on_rebuild_requested(self, basis: str, n_spectra: int) -> None:
        if self.info is None:
            return
        job = self._loaded_job
        if job is None or job.source is None:
            self.show_error("Rebuild spectra", "This volume cannot be reloaded; open it again.")
            return
        self._keep_rotation_on_load = True
        # the same file, raw layout, series, downsample and spacing: only the spectra change
        self.service.open(job.again(basis=basis, n_spectra=n_spectra, image_size=self._build_size(),
                                    label=job.label or self.info.name))

    # ---- service: preparation
    def _on_prepare_started(self, job: PrepareJob) -> None:
        self._current_job = job
        # the job a finished volume came from (by its VolumeInfo.job_id: the next job may have started already)
        self._started_jobs = remember(self._started_jobs, job.job_id, job, keep=4)
        self.progress.setValue(0)
        self.progress_label.setText(f"{job.label}: starting")
        for w in (self.progress_label, self.progress, self.cancel_button):
            w.show()
        if self.frame is None:
            self.canvas.set_placeholder(f"Opening {job.label}…")
        self.statusBar().showMessage(f"Opening {job.label} in the background…", 4000)

    def _on_prepare_progress(self, fraction: float, message: str) -> None:
        value = int(1000 * fraction)
        if abs(value - self.progress.value()) >= 5 or value >= 1000:
            self.progress.setValue(value)
        text = self.progress_label.fontMetrics().elidedText(message, Qt.TextElideMode.ElideRight, 236)
        if text != self.progress_label.text():
            self.progress_label.setText(text)
        if self.frame is None:
            self.canvas.set_placeholder(f"{message}… {100 * fraction:.0f} %")

    def _hide_progress(self) -> None:
        for w in (self.progress_label, self.progress, self.cancel_button):
            w.hide()
        if self.frame is None:
            self.canvas.set_placeholder("Open a volume (Ctrl+O) or drop a file here")

    def _on_prepare_failed(self, message: str) -> None:
        self._hide_progress()
        self.show_error("Cannot open the volume", message)

    def _on_prepare_cancelled(self) -> None:
        self._hide_progress()
        self.statusBar().showMessage("Cancelled; the current view is unchanged.", 5000)

    def _on_series_choice_needed(self, job: PrepareJob, exc: Any) -> None:
        self._hide_progress()
        series = [s for s in getattr(exc, "series", []) if not getattr(s, "problem", "")] or \
            list(getattr(exc, "series", []))
        if not series or self._scripted:
            self.show_error("Several DICOM series", str(exc))
            return
        labels = [getattr(s, "label", str(s)) for s in series]
        label, ok = QInputDialog.getItem(self, "Choose a DICOM series", "The folder holds several series:",
                                         labels, 0, False)
        if ok:
            self.open_path(str(job.source), series_uid=series[labels.index(label)].uid, spacing=job.spacing)

    def _on_too_large(self, job: PrepareJob, exc: Any) -> None:
        """The volume or its spectra would not fit: offer the choices that do, as buttons.

        The renderer's NotEnoughMemoryError lists them (fewer spectra, a downsample factor, no exact edges,
        each with its size); the loader's VolumeTooLargeError names a downsample factor
        (``suggested_downsample``, None when only a crop helps). Factors count from what this job loaded, so
        they multiply ``job.downsample``.
        """
        self._hide_progress()
        choices = list(getattr(exc, "choices", ()))
        if not choices and getattr(exc, "suggested_downsample", None):
            relative = max(2, int(exc.suggested_downsample))
            factor = job.downsample * relative
            choices = [MemoryChoice(f"downsample by {factor} (every {ordinal(factor)} voxel)",
                                    {"downsample": relative}, 0)]
        if self._scripted or not choices:
            self.show_error("Not enough memory", str(exc))
            return
        box = QMessageBox(QMessageBox.Warning, "Not enough memory", f"{exc}\n\nOpen it with one of these changes?",
                          QMessageBox.Cancel, self)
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
            self.open_path(str(job.source), raw=job.raw, series_uid=job.series_uid,
                           downsample=job.downsample * int(changes["downsample"]), spacing=job.spacing)
        else:
            self.service.open(job.again(**changes))

    def _on_raw_params_needed(self, job: PrepareJob, exc: Any) -> None:
        self._hide_progress()
        if self._scripted or job.path is None or not os.path.isfile(job.path):
            self.show_error("Headerless file", str(exc))
            return
        if getattr(exc, "header", None) is not None:  # a header beside the file describes it: open that instead
            self.show_error("Open the header instead", str(exc))
            return
        self.statusBar().showMessage(str(exc), 8000)
        self.import_raw_dialog(job.path, job.spacing)

    def _on_volume_changed(self, info: VolumeInfo) -> None:
        self._hide_progress()
        self._loaded_job = self._started_jobs.get(info.job_id, self._current_job)
        same_volume = self._keep_rotation_on_load and self.info is not None
        self.info = info
        self.estimate = None
        self.controls.set_volume(info)
        self.controls.set_error(None)
        self.histogram.set_histogram(info.values, info.hist, info.floor, info.units)
        self._add_recent(self._loaded_job, info)
        tf = self.state.transfer if same_volume else self._initial_transfer(info)
        pending = self._pending_state or {}
        self._pending_state = None
        if any(k in pending for k in ("mode", "lo", "hi", "soft")):
            mode = pending.get("mode", tf.mode)
            lo = float(pending.get("lo", tf.lo))
            hi = pending.get("hi", tf.hi if tf.hi is not None else info.value_range[1])
            tf = TransferFunction(mode, lo, float(hi) if mode == "window" else None, float(pending.get("soft", tf.soft)))
        if not same_volume:
            # the field of view is the volume's diagonal (no view ever clips); fit the largest side instead
            extent = max(n * s for n, s in zip(info.shape, info.spacing))
            self.canvas.set_fit_zoom(min(1.6, info.field_of_view / max(extent, 1e-9)))
            self.state.set_display(auto_window=True)  # auto window/level on load
        self.state.set_transfer(tf, finished=False)
        self.controls.set_transfer(tf)
        self.histogram.set_transfer(tf)
        rotation = pending.get("rotation")
        if rotation is None:
            rotation = self.state.rotation if same_volume else named_view("anterior")
        self._last_request_key = None
        self.state.set_rotation(rotation, finished=True)  # renders final
        if not same_volume:
            self.zoom_to_fit()  # the object, not the air around it
        self.setWindowTitle(f"{info.name} – FVR viewer")
        self.canvas.set_info_text(self._info_line())
        self._update_actions()
        self.statusBar().showMessage(
            f"{info.name}: {info.shape[0]}×{info.shape[1]}×{info.shape[2]} voxels, "
            f"{info.basis_description}, built in {info.preprocess_seconds:.1f} s", 8000)
        if info.warnings:
            self.show_error("Opened with warnings", "\n".join(info.warnings), warning=True)
        self.volume_loaded.emit(info)

    def _initial_transfer(self, info: VolumeInfo) -> TransferFunction:
        """The transfer function last used for this kind of data, if it fits the value range; else a default."""
        raw = None if self._scripted else self._settings.value(f"transfer/{info.kind}")
        if raw:
            try:
                d = json.loads(str(raw))
                tf = TransferFunction(d["mode"], float(d["lo"]), None if d.get("hi") is None else float(d["hi"]),
                                      float(d.get("soft", 0.0)))
                lo, hi = info.value_range
                if lo <= tf.lo <= hi and (tf.hi is None or tf.hi <= hi):
                    return tf
            except (ValueError, KeyError, TypeError):
                pass
        return default_transfer(info)

    def _on_volume_released(self) -> None:
        self.info = None
        self.frame = None
        self.canvas.set_frame(None)
        self.canvas.set_placeholder("Making room for the new volume…")
        self.controls.set_volume(None)
        self._update_actions()

    # ================================================================================= rendering
    def _request_render(self, quality: str, dragging: bool = False) -> None:
        """Ask for a frame of the current state; during a drag the error estimate is refreshed at most every
        ESTIMATE_MS (it costs the render thread a few ms per frame)."""
        if self.info is None:
            return
        self._refine_timer.stop()
        req = self.state.to_request(quality, self.render_size(), self.antialias)
        self._last_request_key = (quality, np.round(req.rotation, 12).tobytes())
        now = time.perf_counter()
        estimate = not dragging or now - self._last_estimate_request >= ESTIMATE_MS / 1000.0
        if estimate and quality == "final":
            self._last_estimate_request = now
        self.service.request(req, estimate=estimate)

    def _final_view_cached(self) -> bool:
        """True if the last request was final quality at the current rotation: a new transfer only reweights."""
        return self._last_request_key == ("final", np.round(self.state.rotation, 12).tobytes())

    def _on_rotation_changed(self, _rotation: np.ndarray) -> None:
        self._request_render("preview")
        self._settle_timer.start()

    def _on_rotation_change_finished(self, _rotation: np.ndarray) -> None:
        self._settle_timer.stop()
        self._request_render("final")

    def _on_transfer_changed(self, tf: TransferFunction, finished: bool = False) -> None:
        self.controls.set_transfer(tf)
        self.histogram.set_transfer(tf)
        self._mark_panels_dirty()  # the info line follows with the next frame
        if self._final_view_cached():
            self._request_render("final", dragging=not finished)  # same view: a reweight, about a millisecond
        elif finished:
            self._settle_timer.stop()
            self._request_render("final")
        else:
            self._request_render("preview")
            self._settle_timer.start()

    def _on_transfer_change_finished(self, tf: TransferFunction) -> None:
        self._on_transfer_changed(tf, finished=True)
        if self.info is not None and not self._scripted:
            self._settings.setValue(f"transfer/{self.info.kind}", json.dumps(tf.to_dict()))

    def _snap(self, value: float) -> float:
        """A threshold from the mouse or a key, rounded to a whole number on integer data (whole HU)."""
        return float(round(value)) if self.info is not None and self.info.integer_values else float(value)

    def _on_histogram_line(self, lo: float | None, hi: float | None, finished: bool) -> None:
        tf = self.state.transfer
        new_lo = tf.lo if lo is None else self._snap(lo)
        new_hi = tf.hi if hi is None else self._snap(hi)
        if tf.mode == "window" and new_hi is not None and new_hi < new_lo:
            new_lo, new_hi = (new_hi, new_lo) if lo is None else (new_lo, new_lo)
        self.state.set_transfer(TransferFunction(tf.mode, new_lo, new_hi if tf.mode == "window" else None, tf.soft),
                                finished=finished)

    def keeps_nothing(self, transfer: TransferFunction) -> bool:
        """Whether ``transfer`` keeps no voxel of the current volume (its exact image is empty)."""
        return self.info is not None and kept_fraction(self.info.values, self.info.hist, self.info.floor,
                                                       transfer) == 0.0

    def _on_frame_ready(self, frame: Frame) -> None:
        self.frame = frame
        # an image that keeps nothing is pure truncation leak: fitting the window to it would show ringing as data
        if self.state.display.auto_window and not self.keeps_nothing(frame.transfer):
            self.state.set_display(window=auto_window(frame.image))
        self.canvas.set_frame(frame)
        if self._panels_dirty or self._pending_weight is not None:
            self._refresh_panels(force=False)  # in the same window flush as the frame
        self.frame_displayed.emit(frame)
        if self._matches_state(frame) and frame.quality == "final" and self.service.idle:
            refined = self.service.is_refined(frame)
            if self.refine_enabled and not refined and self.info is not None:
                self._refine_timer.start()
            else:
                if refined:
                    self.statusBar().showMessage("Exact image for this transfer function (refined)", 4000)
                self.view_settled.emit(frame)
            self.canvas.set_info_text(self._info_line())

    def _matches_state(self, frame: Frame) -> bool:
        return frame.transfer == self.state.transfer and frame.antialiased == self.antialias and np.allclose(
            frame.geometry.rotation, self.state.rotation, atol=1e-9)

    def _on_refine_due(self) -> None:
        if self.info is None or not self.service.idle or self.trackball.dragging:
            return
        req = self.state.to_request("final", self.render_size(), self.antialias)
        if self.service.refine(req):
            # the worker renders this view at final quality after refining, so it is cached again
            self._last_request_key = ("final", np.round(req.rotation, 12).tobytes())
            self.statusBar().showMessage("Refining: making this transfer function exact…")

    def _on_render_failed(self, request_id: int, message: str) -> None:
        if message.startswith("could not refine"):
            self.refine_enabled = False
            self.act_refine.setChecked(False)
            if self.frame is not None:
                self.view_settled.emit(self.frame)
        self.show_error("Rendering failed", message)

    def _on_diagnostics_ready(self, diag: dict) -> None:
        if "effective_weight" in diag and diag.get("transfer") == self.state.transfer:
            self._pending_weight = diag["effective_weight"]
            self._mark_panels_dirty()
        if "image_relative_error" in diag:
            self.estimate = {k: diag[k] for k in ("image_relative_error", "paper_bound", "refined", "kept_fraction")
                             if k in diag}
            self._mark_panels_dirty()
        if "error" in diag:
            self.statusBar().showMessage(f"error estimate unavailable: {diag['error']}", 5000)

    def _mark_panels_dirty(self) -> None:
        self._panels_dirty = True
        if not self._panel_timer.isActive():
            self._panel_timer.start()

    def _refresh_panels(self, force: bool = True) -> None:
        """Apply the pending side-panel updates (called with a frame, or by the panel timer)."""
        now = time.perf_counter()
        if not force and now - self._panels_refreshed_at < PANEL_MS / 1000.0:
            return
        self._panel_timer.stop()
        self._panels_refreshed_at = now
        if self._pending_weight is not None:
            self.histogram.set_effective_weight(*self._pending_weight)
            self._pending_weight = None
        self.histogram.flush()
        if self._panels_dirty:
            self._panels_dirty = False
            self.controls.set_error(self.estimate)
            self.controls.set_display(self.state.display)
            self.canvas.set_info_text(self._info_line())

    def _info_line(self) -> str:
        if self.info is None:
            return ""
        tf = self.state.transfer
        units = f" {self.info.units}" if self.info.units else ""
        text = f"{self.info.name} · {tf.describe()}{units}"
        if self.keeps_nothing(tf):
            lo, hi = self.info.value_range
            return text + f" · nothing kept: the values span {lo:g}..{hi:g}{units}"
        if self.estimate and self.frame is not None and self.service.is_refined(self.frame) \
                and self.frame.transfer == tf:
            text += " · exact"
        elif self.estimate and "image_relative_error" in self.estimate and math.isfinite(
                self.estimate["image_relative_error"]):
            text += f" · error ≈ {100 * self.estimate['image_relative_error']:.1f} %"
        return text

    def _on_display_changed(self, display: Any) -> None:
        self.canvas.set_window(*display.window)
        self.canvas.set_invert(display.invert)
        self.act_invert.setChecked(display.invert)
        self._mark_panels_dirty()  # the auto window changes with every frame: the numbers follow lazily

    def _on_cursor_moved(self, info: dict | None) -> None:
        if info is None or self.info is None:
            self.cursor_label.setText("")
            return
        x, y, z = info["world"]
        units = f"{self.info.units}·mm" if self.info.units else "value·mm"
        self.cursor_label.setText(f"pixel ({info['row']}, {info['col']})  {info['value']:.4g} {units}   "
                                  f"LPS ({x:.1f}, {y:.1f}, {z:.1f}) mm")

    # ============================================================================== view commands
    def set_view(self, name: str) -> None:
        """One of the six patient views."""
        self.state.set_rotation(named_view(name), finished=True)
        self.statusBar().showMessage(f"{name.capitalize()} view", 2000)

    def reset_view(self) -> None:
        self.set_view("anterior")
        self.zoom_to_fit()

    def zoom_to_fit(self) -> None:
        """Zoom and pan so the object (its box, as seen in the current view) fills the image area."""
        info = self.info
        if info is not None and info.content is not None and info.center is not None:
            r = self.state.rotation
            rel = info.content - info.center
            u, v = rel @ r[:, 0], rel @ r[:, 1]
            self.canvas.set_fit_region((0.5 * (u.max() + u.min()), 0.5 * (v.max() + v.min())),
                                       (u.max() - u.min(), v.max() - v.min()), info.field_of_view)
        self.canvas.zoom_to_fit()

    def roll(self, degrees: float) -> None:
        """Turn the image in its plane (clockwise for positive degrees)."""
        from fvr_core.views import axis_angle_quaternion, quaternion_to_matrix  # noqa: PLC0415

        r = self.state.rotation
        turn = quaternion_to_matrix(axis_angle_quaternion(r[:, 2], math.radians(degrees)))
        self.state.set_rotation(turn @ r, finished=True)

    def set_mode(self, mode: str) -> None:
        tf = self.state.transfer
        hi = tf.hi
        if mode == "window" and (hi is None or hi < tf.lo) and self.info is not None:
            hi = self.info.value_range[1]
        self.state.set_transfer(TransferFunction(mode, tf.lo, hi if mode == "window" else None, tf.soft))

    def set_threshold(self, tau: float, finished: bool = True) -> None:
        tf = self.state.transfer
        hi = tf.hi if tf.mode == "window" else None
        if hi is not None and tau > hi:
            hi = tau
        self.state.set_transfer(TransferFunction(tf.mode, float(tau), hi, tf.soft), finished=finished)

    def nudge_threshold(self, steps: int) -> None:
        if self.info is None:
            return
        lo, hi = self.info.value_range
        step = max(1.0, (hi - lo) / 400.0) if self.info.units or self.info.integer_values else (hi - lo) / 400.0
        self.set_threshold(float(np.clip(self._snap(self.state.transfer.lo + steps * step), lo, hi)))

    def fit_window(self) -> None:
        """Fit the grey window to the current frame once (and stop following frames)."""
        if self.frame is not None:
            self.state.set_display(window=auto_window(self.frame.image), auto_window=False)

    def set_image_size(self, size: int) -> None:
        """Final-quality image size in pixels, or 0 for auto (see :meth:`render_size`); previews render half."""
        self.image_size = int(size)
        self._settings.setValue("render/image_size", self.image_size)
        for act in self._size_actions:
            act.setChecked(act.data() == self.image_size)
        self._last_request_key = None
        self._request_render("final")

    def _build_size(self) -> int:
        """The image size a new renderer is made for (its default and planned FFTs): the chosen size, or 256
        under auto (frames then ask for their own size, see :meth:`render_size`)."""
        return self.image_size or 256

    def render_size(self) -> int:
        """The final image's size in pixels: the chosen one, or (auto) the data's resolution over the field of
        view (pixels as fine as the finest voxel spacing) but no finer than the screen shows the image at the
        current zoom, 128..1536 pixels."""
        if self.image_size > 0 or self.info is None:
            return self._build_size()
        data = self.info.field_of_view / max(min(self.info.spacing), 1e-9)
        screen = self.canvas.image_side_device_pixels()
        size = int(np.clip(min(data, screen if screen > 0 else data), 128, 1536))
        return size + size % 2

    def _on_zoom_finished(self) -> None:
        """Auto resolution follows the zoom: a new final frame when the size it asks for changed."""
        if self.image_size == 0 and self.frame is not None and self.info is not None:
            if self.frame.quality == "final" and self.frame.geometry.shape[0] != self.render_size():
                self._last_request_key = None
                self._request_render("final")

    def set_antialias(self, on: bool) -> None:
        """Suppress ringing (fvr_core.antialias) in the frames from now on; the current view is drawn again."""
        self.antialias = bool(on)
        self.act_antialias.setChecked(self.antialias)
        if not self._scripted:
            self._settings.setValue("render/antialias", "true" if self.antialias else "false")
        self._request_render("final")

    def _toggle_refine(self) -> None:
        self.refine_enabled = self.act_refine.isChecked()
        self._settings.setValue("render/refine", "true" if self.refine_enabled else "false")
        if self.refine_enabled and self.frame is not None:
            self._refine_timer.start()

    def set_pending_state(self, mode: str | None = None, lo: float | None = None, hi: float | None = None,
                          soft: float | None = None, rotation: np.ndarray | None = None) -> None:
        """Transfer-function fields and/or a rotation for the next volume installed (the command line);
        fields not given keep the volume's default."""
        d: dict = {k: v for k, v in (("mode", mode), ("lo", lo), ("hi", hi), ("soft", soft)) if v is not None}
        if rotation is not None:
            d["rotation"] = np.asarray(rotation, dtype=float)
        self._pending_state = d or None

    # ================================================================================== exporting
    def screenshot(self) -> QPixmap:
        """The whole window as shown, including the GL canvas and its annotations."""
        pixmap = self.grab()
        painter = QPainter(pixmap)
        try:
            painter.drawImage(self.canvas_container.mapTo(self, QPoint(0, 0)), self.canvas.grab_image())
        finally:
            painter.end()
        return pixmap

    def windowed_image(self) -> np.ndarray | None:
        """The current frame as 8-bit grey levels, windowed and inverted as shown."""
        if self.frame is None:
            return None
        d = self.state.display
        return window_to_uint8(self.frame.image, d.window, d.invert)

    def export_image(self, path: str, overwrite: bool = False) -> bool:
        """Write the current frame (type from the extension) and ``path.json``; asks before replacing files."""
        if self.frame is None or self.info is None:
            self.show_error("Save image", "There is no image to save yet.")
            return False
        existing = [p for p in export_paths(path) if p.exists()]
        if existing and not overwrite and not self._confirm_overwrite(existing):
            self.statusBar().showMessage("Not saved: the files exist.", 5000)
            return False
        try:
            written = export_frame(path, self.frame, self.info, self.state.display, self.estimate)
        except (OSError, ValueError) as exc:
            self.show_error("Save image", f"Could not save {os.path.basename(path)}: {exc}")
            return False
        self._settings.setValue("files/last_export_folder", str(Path(path).parent))
        self.statusBar().showMessage(f"Saved {written[0]} and {written[1].name}", 6000)
        return True

    def _confirm_overwrite(self, paths: list[Path]) -> bool:
        names = "\n".join(str(p) for p in paths)
        answer = QMessageBox.question(self, "Replace files?", f"These files exist:\n{names}\n\nReplace them?",
                                      QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
                                      QMessageBox.StandardButton.No)
        return answer == QMessageBox.StandardButton.Yes

    def save_dialog(self) -> None:
        if self.frame is None or self.info is None:
            return
        folder = str(self._settings.value("files/last_export_folder", self._last_folder()))
        # "dicomdirtests · SmartScore - Gated 0.5 sec" -> "dicomdirtests_SmartScore_-_Gated_0_5_sec"
        bare = re.sub(r"\.(nii\.gz|[A-Za-z]{2,5})$", "", Path(self.info.name).name)  # head.nii.gz -> head
        stem = re.sub(r"[^\w\-]+", "_", bare).strip("_")
        stem = stem or "fvr"
        suggestion = os.path.join(folder, f"{stem}_{self.state.transfer.mode}_{self.state.transfer.lo:g}.png")
        path, chosen = QFileDialog.getSaveFileName(self, "Save image", suggestion, ";;".join(EXPORT_FILTERS))
        if not path:
            return
        try:
            final = settle_extension(path, EXPORT_SUFFIXES, EXPORT_FILTERS.get(chosen, ".png"))
        except ValueError as exc:  # e.g. a.jpg: not offered (and never silently a.jpg.png)
            self.show_error("Save image", str(exc))
            return
        # the dialog asked about replacing the very name it returned (if that existed), and the image's sidecar
        # goes with it; any other existing file (the name with the extension added, a lone sidecar) is asked here
        confirmed = final == path and Path(final).exists()
        existing = [] if confirmed else [p for p in export_paths(final) if p.exists()]
        if existing and not self._confirm_overwrite(existing):
            self.statusBar().showMessage("Not saved: the files exist.", 5000)
            return
        self.export_image(final, overwrite=True)

    def copy_image(self) -> None:
        image = self.windowed_image()
        if image is None:
            return
        rows, cols = image.shape
        qimage = QImage(np.ascontiguousarray(image).data, cols, rows, cols, QImage.Format.Format_Grayscale8).copy()
        QGuiApplication.clipboard().setImage(qimage)
        self.statusBar().showMessage("Image copied to the clipboard", 3000)

    def turntable_dialog(self) -> None:
        if self.frame is None or self.info is None:
            return
        dialog = TurntableDialog(self)
        if dialog.exec() != TurntableDialog.DialogCode.Accepted:
            return
        folder = str(self._settings.value("files/last_export_folder", self._last_folder()))
        path, _ = QFileDialog.getSaveFileName(self, "Save turntable", os.path.join(folder, "turntable.gif"),
                                              "Animated GIF (*.gif)")
        if not path:
            return
        try:
            final = settle_extension(path, (".gif",), ".gif")
        except ValueError as exc:
            self.show_error("Turntable", str(exc))
            return
        # the dialog confirmed only the name it returned; 'movie' typed over an existing movie.gif is asked here
        if final != path and Path(final).exists() and not self._confirm_overwrite([Path(final)]):
            self.statusBar().showMessage("Not saved: the file exists.", 5000)
            return
        self.export_turntable(final, int(dialog.frames.value()), float(dialog.fps.value()))

    def export_turntable(self, path: str, n_frames: int = 36, fps: float = 12.0) -> None:
        """Render a turntable GIF in the background, with a progress dialog that can cancel it (after checking
        that the file can be written: no frame is rendered for a target that would fail)."""
        problem = target_problem(path)
        if problem is not None:
            self.show_error("Turntable", f"Cannot save the turntable: {problem}")
            return
        job = TurntableJob(path, self.state.rotation, self.state.transfer, n_frames, fps,
                           None if self.state.display.auto_window else self.state.display.window,
                           self.state.display.invert, self.render_size(), self.antialias)
        dialog = QProgressDialog("Rendering the turntable…", "Cancel", 0, n_frames, self)
        dialog.setWindowTitle("Turntable")
        dialog.setWindowModality(Qt.WindowModality.WindowModal)
        dialog.setMinimumDuration(0)
        dialog.canceled.connect(self.service.cancel_turntable)
        dialog.show()
        self._turntable_dialog = dialog
        self.service.render_turntable(job)

    def _on_turntable_progress(self, done: int, total: int) -> None:
        if self._turntable_dialog is not None:
            self._turntable_dialog.setValue(done)

    def _close_turntable_dialog(self) -> None:
        if self._turntable_dialog is not None:
            self._turntable_dialog.canceled.disconnect()
            self._turntable_dialog.close()
            self._turntable_dialog = None
        self._last_request_key = None  # the turntable replaced the renderer's cached view
        self._request_render("final")

    def _on_turntable_finished(self, path: str) -> None:
        self._close_turntable_dialog()
        self.statusBar().showMessage(f"Saved the turntable to {path}", 6000)

    def _on_turntable_failed(self, message: str) -> None:
        self._close_turntable_dialog()
        if message == "cancelled":
            self.statusBar().showMessage("Turntable cancelled", 4000)
        else:
            self.show_error("Turntable", message)

    # ============================================================================ messages, help
    def show_error(self, title: str, message: str, warning: bool = False) -> None:
        """Show a message without blocking (a window-modal box in the GUI; in scripted mode the launcher
        prints it). ``warning``: the work went on (a volume opened with warnings), not an error."""
        self.statusBar().showMessage(message, 10000)
        if warning:
            self.warning_shown.emit(message)
        else:
            self.last_error = message
            self.error_shown.emit(message)
        if self._scripted:
            return
        icon = QMessageBox.Icon.Information if warning else QMessageBox.Icon.Warning
        box = QMessageBox(icon, title, message, QMessageBox.StandardButton.Ok, self)
        box.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        box.finished.connect(lambda _=0, b=box: self._message_boxes.remove(b) if b in self._message_boxes else None)
        self._message_boxes.append(box)
        box.open()

    def show_help(self) -> None:
        box = QMessageBox(QMessageBox.Icon.Information, "Mouse and keys", SHORTCUTS_HELP,
                          QMessageBox.StandardButton.Ok, self)
        box.setTextFormat(Qt.TextFormat.RichText)
        box.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        box.open()

    def show_about(self) -> None:
        QMessageBox.about(self, "About FVR viewer",
                          "Fourier volume rendering: X-ray-like projections of CT and MR volumes with an "
                          "interactive threshold transfer function.\n\nImage values are line integrals of the "
                          "classified volume (value − floor)·w(value) in value·mm.")

    # ============================================================================ drag and drop
    def dragEnterEvent(self, event: QDragEnterEvent) -> None:  # noqa: N802 - Qt override
        if event.mimeData().hasUrls() and any(u.isLocalFile() for u in event.mimeData().urls()):
            event.acceptProposedAction()
        else:
            event.ignore()

    def dropEvent(self, event: QDropEvent) -> None:  # noqa: N802 - Qt override
        paths = [u.toLocalFile() for u in event.mimeData().urls() if u.isLocalFile()]
        if paths:
            event.acceptProposedAction()
            self.open_path(paths[0])

    # ================================================================================== closing
    def keyPressEvent(self, event: QKeyEvent) -> None:  # noqa: N802 - Qt override
        # keyboards (or platforms) where Shift+] reaches Qt only as '}' do not match the "Shift+]" shortcut
        braces = {Qt.Key.Key_BraceLeft: 0, Qt.Key.Key_BraceRight: 1}
        if event.key() in braces and self.info is not None:
            self._more_threshold_actions[braces[Qt.Key(event.key())]].trigger()
            event.accept()
            return
        super().keyPressEvent(event)

    def eventFilter(self, obj: QObject, event: QEvent) -> bool:  # noqa: N802 - Qt override
        """A press on the image ends an edit in a side-panel box, as a click elsewhere does in any form: the
        typed value is applied (the image takes no keyboard focus, so the box would keep it and the next view
        key would type into it)."""
        if obj is self.canvas and event.type() == QEvent.Type.MouseButtonPress:
            focused = QApplication.focusWidget()
            if focused is not None and focused.window() is self:
                focused.clearFocus()
        return False

    def closeEvent(self, event: QCloseEvent) -> None:  # noqa: N802 - Qt override
        if not self._scripted:
            self._settings.setValue("window/geometry", self.saveGeometry())
            self._settings.setValue("window/state", self.saveState())
        self._settle_timer.stop()
        self._refine_timer.stop()
        self.service.shutdown()
        super().closeEvent(event)
