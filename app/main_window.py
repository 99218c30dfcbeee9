"""MainWindow: builds the view model, the render service, the widgets and the controllers, and lays them out.

Who connects what: each part connects itself to the model and the service it is given (see their modules);
the window adds the menus, the toolbar and the status bar, and persists its layout and render settings.
"""

from __future__ import annotations

import gc
import os
from typing import Any

from PySide6.QtCore import QEventLoop, QPoint, QSettings, Qt, Signal
from PySide6.QtGui import (
    QCloseEvent,
    QDragEnterEvent,
    QDropEvent,
    QKeyEvent,
    QPainter,
    QPixmap,
)
from PySide6.QtWidgets import (
    QApplication,
    QDockWidget,
    QLabel,
    QMainWindow,
    QMenu,
    QMessageBox,
    QProgressBar,
    QPushButton,
    QScrollArea,
    QWidget,
)

from .actions import build_actions
from .canvas import ImageCanvas, embed_canvas
from .controls import ControlsPanel
from .effects_panel import EffectsController
from .exporting import ExportController
from .histogram import HistogramPanel
from .history import History
from .info_panel import SourcePanel
from .install import PrepareProgress, VolumeInstaller
from .model import ViewModel
from .navigator import NavigatorPane
from .opening import OpenController
from .panels import PanelSync
from .preset_menu import PresetController
from .presets import PresetStore
from .recent import RecentFiles
from .scheduler import RenderScheduler
from .service import RenderService
from .status import StatusLine
from .trackball import PressEndsEditing, Trackball, WindowLevelDrag

__all__ = ["MainWindow"]


_collector = None


#: modules the viewer would import on first use, after the start-up freeze: the basis's eigensolver and ringing
#: suppression (scipy), the image and movie writers (PIL, imageio). Imported late, their objects (283 modules,
#: about 55k objects with numba's parallel layer) went through the young generations, and the first generation-1
#: collection after each import, on the GUI thread, took 25-50 ms (the head's bench_gui: 48 ms of GUI-thread CPU
#: in a 56 ms stall). Imported before the freeze (0.48 s at start-up) they are never traversed again.
_LATE_IMPORTS = ("scipy.sparse.linalg", "scipy.linalg", "scipy.fft", "threadpoolctl", "PIL.Image", "imageio.v3")


def _import_late_modules() -> None:
    """Import :data:`_LATE_IMPORTS`, PIL's format plugins and numba's parallel layer
    (:func:`fvr_core.warmup.load_runtime`) now, before the start-up freeze."""
    import importlib

    import PIL.Image

    from fvr_core.warmup import load_runtime

    for name in _LATE_IMPORTS:
        importlib.import_module(name)
    PIL.Image.init()
    load_runtime()


def _software_gl_in_the_gui_thread() -> None:
    """On 2 cores, Mesa's software GL (llvmpipe) rasterises in the thread that draws, not in threads of its own.

    Its two rasteriser threads competed for the 2 cores with the render thread's kernels while the GUI thread
    waited for them: with the 3-D pane open on the head CT the GUI thread's longest stall was 49-85 ms in 5
    bench_gui runs (wall 2-4x its CPU time in those gaps), with ``LP_NUM_THREADS=0`` 40-62 ms in 9 (6 within
    50 ms) and the pane's frame 7-8 ms instead of 10-15. Read when the first GL context is made; a value the
    user set is kept, and other GL drivers ignore it. (Not measured on more cores: left to Mesa there.)"""
    if (os.cpu_count() or 1) <= 2:
        os.environ.setdefault("LP_NUM_THREADS", "0")


def _one_blas_thread() -> None:
    """The viewer's BLAS calls (the basis's small matrix products, a frame's coefficients) run in one thread.

    OpenBLAS's worker threads spin for a while after every threaded call: the render thread's small products woke
    them on every frame, and during a threshold drag on the head CT they spun 7 % of both cores (perf), time the
    GUI thread, the FFTs and the compiled kernels lost on 2 cores. The heavy work is FFTW's and numba's, which
    have threads of their own."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")


def _collect_in_gui_thread() -> None:
    """Once per process: cyclic garbage is collected only in the GUI thread, on a timer.

    A collection on a worker thread that frees a Qt object (a closed dialog, a window's plot items) deadlocks
    PySide6: the worker holds Qt's object mutex and waits for the GIL while the GUI thread, holding the GIL,
    deletes a widget and waits for that mutex. pyqtgraph's GarbageCollector turns automatic collection off and
    collects on a 1 s GUI-thread timer instead. The start-up's objects (imports of numba, VTK, Qt: hundreds of
    thousands, never garbage) go to the permanent generation (``gc.freeze``) so the full collections skip them.
    """
    global _collector
    if _collector is None:
        from pyqtgraph.util.garbage_collector import GarbageCollector

        _import_late_modules()
        gc.collect()
        gc.freeze()
        _collector = GarbageCollector(interval=1.0)


class MainWindow(QMainWindow):
    """The viewer window.

    Parameters
    ----------
    scripted : bool
        Batch mode (``--screenshot``/``--quit``): a fixed size, no restored geometry and no dialogs.

    Attributes
    ----------
    state : ViewModel
        What is drawn and its edit rules; every widget shows it and every edit goes through it.
    scheduler, panels, opener, installer, recent, exporter, progress
        The RenderScheduler, PanelSync, OpenController, VolumeInstaller, RecentFiles, ExportController and
        PrepareProgress (see their modules).

    Signals
    -------
    frame_displayed(object), view_settled(object)
        The scheduler's: a Frame went to the canvas; the final frame of the current state is shown.
    volume_loaded(object)
        The installer's: VolumeInfo of a newly installed volume.
    error_shown(str)
        An error message was shown to the user (also in the status bar).
    warning_shown(str)
        A warning was shown (the volume opened, but the loader repaired or assumed something).
    """

    error_shown = Signal(str)
    warning_shown = Signal(str)

    def __init__(self, scripted: bool = False, parent: QWidget | None = None) -> None:
        _software_gl_in_the_gui_thread()  # before any GL context of the process
        super().__init__(parent)
        self.setWindowTitle("FVR viewer")
        self.setAcceptDrops(True)
        self._scripted = scripted
        self._settings = settings = QSettings()
        self.last_error = ""
        self._message_boxes: list[QMessageBox] = []
        self.status_line = StatusLine(self.statusBar(), self)
        status = self.status_line.show  # notices wait while a message the user asked for is being read
        self.state = model = ViewModel()
        self.history = History(model)  # undo/redo of the transfer function and the view (Edit menu)
        self.service = RenderService(self)
        self.canvas = ImageCanvas()
        self.history.follow_framing(self.canvas.framing, self.canvas.set_framing)  # zoom and pan are steps too
        self.canvas.framing_change_finished.connect(self.history.record)
        self.trackball = Trackball(self.canvas, model)
        self.window_level = WindowLevelDrag(self.canvas, model)  # after the trackball: it sees Ctrl+left first
        PressEndsEditing(self.canvas, self)  # last: a press on the image first ends typing in a side-panel box
        self.controls = ControlsPanel(model)
        self.histogram = HistogramPanel(model)
        self.source_panel = SourcePanel(model)
        self.panels = PanelSync(model, self.service, self.canvas, self.controls, self.histogram, self)
        self.scheduler = RenderScheduler(model, self.service, self.canvas, self.trackball, self.panels, self)
        # batch runs are reproducible: they ignore the remembered resolution, refinement and ringing choice
        # 0: "auto", the data's resolution up to the screen's (see render_size); batch runs keep 256 pixels
        self.scheduler.image_size = 256 if scripted else int(settings.value("render/image_size", 0))
        self.scheduler.refine_enabled = scripted or str(settings.value("render/refine", "true")).lower() == "true"
        self.scheduler.antialias = not scripted and str(settings.value("render/antialias", "true")).lower() == "true"
        self.recent_menu = QMenu("Open &recent", self)
        self.recent = RecentFiles(self.recent_menu, settings, scripted, status, self)
        self.installer = VolumeInstaller(
            model,
            self.service,
            self.scheduler,
            self.panels,
            self.canvas,
            self.recent,
            settings,
            scripted,
            self.show_error,
            status,
            self,
        )
        self.opener = OpenController(
            self,
            model,
            self.service,
            self.scheduler,
            self.installer,
            self.controls,
            settings,
            scripted,
            self.show_error,
            status,
        )
        self.exporter = ExportController(
            self,
            model,
            self.service,
            self.scheduler,
            self.panels,
            settings,
            self.show_error,
            status,
            self.status_line.hold,
        )
        # a new file's history starts at its opening state (fitted or remembered framing); a crop is a step
        self.history.follow_crop(lambda b: self.opener.crop(b, refit=False), lambda: self.installer.same_volume)
        self.installer.volume_loaded.connect(self.history.installed)
        # the 3-D pane: hidden until shown; its frames keep out of the X-ray's paints
        self.navigator = NavigatorPane(model, self.opener.crop, self, xray_busy=self.canvas.paint_busy)
        self.canvas.wait_for = self.navigator.quiet_left
        self.presets = PresetController(self, model, PresetStore(), self.show_error, status)
        # colour classes, depth cue and shading: a dock of its own and the histogram's class regions
        self.effects = EffectsController(
            self, model, self.scheduler, self.service, self.histogram, self.exporter, self.show_error, status
        )
        effects = self.effects.model  # a finished effects change is an undo step too
        self.history.follow_effects(lambda: effects.effects, effects.restore)
        effects.changed.connect(self.history.record_effects)
        self.installer.follow_effects(self.effects.model)  # and remembered with the file (Open recent)
        self.frame_displayed = self.scheduler.frame_displayed
        self.view_settled = self.scheduler.view_settled
        self.volume_loaded = self.installer.volume_loaded

        # the GL canvas is a window of its own inside a container widget (see canvas.py for why)
        self.canvas_container = embed_canvas(self.canvas, self)
        self.setCentralWidget(self.canvas_container)
        self._build_docks()
        self._build_status_bar()
        self.progress = PrepareProgress(
            self.service,
            self.scheduler,
            self.canvas,
            self.progress_label,
            self.progress_bar,
            self.cancel_button,
            self.show_error,
            status,
            self,
        )
        build_actions(self)

        # ---- what the window itself shows
        model.volume_changed.connect(self._on_volume_changed)
        self.canvas.invert_changed.connect(self.act_invert.setChecked)  # the canvas follows the model
        self.recent.open_requested.connect(lambda kwargs: self.opener.open_path(**kwargs))
        self.controls.display_box.set_auto_action(self.act_auto)
        self.controls.notice.connect(lambda message: self.status_line.hold(message, 8000))
        self.canvas.cursor_moved.connect(self._on_cursor_moved)
        self.canvas.gl_failed.connect(lambda msg: self.show_error("OpenGL", msg))
        self.canvas.files_dropped.connect(lambda paths: self.opener.open_path(paths[0]))
        for source in (self.scheduler, self.panels):
            source.notice.connect(status)
        self.scheduler.render_failed.connect(lambda message: self.show_error("Rendering failed", message))
        self.scheduler.refine_failed.connect(lambda _message: self.act_refine.setChecked(False))
        self._restore_window()
        self._update_actions()
        _one_blas_thread()
        _collect_in_gui_thread()

    # =============================================================================== construction
    def _build_docks(self) -> None:
        scroll = QScrollArea()
        scroll.setWidget(self.controls)
        scroll.setWidgetResizable(True)
        scroll.setMinimumWidth(330)
        right = QDockWidget("Controls", self)
        right.setObjectName("controls_dock")
        right.setWidget(scroll)
        right.setFeatures(
            QDockWidget.DockWidgetFeature.DockWidgetMovable | QDockWidget.DockWidgetFeature.DockWidgetFloatable
        )
        self.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, right)
        bottom = QDockWidget("Histogram and weight", self)
        bottom.setObjectName("histogram_dock")
        bottom.setWidget(self.histogram)
        bottom.setFeatures(right.features())
        self.addDockWidget(Qt.DockWidgetArea.BottomDockWidgetArea, bottom)
        self.resizeDocks([bottom], [210], Qt.Orientation.Vertical)
        source = QDockWidget("Patient and study", self)
        source.setObjectName("source_dock")
        source.setWidget(self.source_panel)
        source.setFeatures(right.features())
        self.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, source)
        self.tabifyDockWidget(right, source)
        # a tab beside Controls, not stacked over it: stacked, it pushed the Display box out of sight
        self.tabifyDockWidget(right, self.effects.dock)
        right.raise_()
        nav = self.navigator
        nav.setFeatures(right.features() | QDockWidget.DockWidgetFeature.DockWidgetClosable)
        self.addDockWidget(Qt.DockWidgetArea.LeftDockWidgetArea, nav)
        nav.hide()  # shown from the View menu (F4); a restored layout may show it
        nav.toggleViewAction().setShortcut("F4")
        self._docks = (right, bottom, source, nav)

    def _build_status_bar(self) -> None:
        bar = self.statusBar()
        self.cursor_label = QLabel("")
        self.cursor_label.setMinimumWidth(380)
        self.cursor_label.setToolTip(
            "Pixel under the cursor: line integral and world position (LPS, mm) on the "
            "image plane through the volume centre"
        )
        self.progress_bar = QProgressBar()
        self.progress_bar.setRange(0, 1000)
        self.progress_bar.setMaximumWidth(220)
        self.progress_bar.setTextVisible(False)
        self.progress_label = QLabel("")
        self.progress_label.setFixedWidth(240)  # a label that changes width would relayout the whole window
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setToolTip("Stop loading / building spectra (Esc); the current view stays")
        for w in (self.progress_label, self.progress_bar, self.cancel_button):
            bar.addPermanentWidget(w)
            w.hide()
        bar.addPermanentWidget(self.cursor_label)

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
        has = self.state.info is not None
        for a in (
            self.act_save,
            self.act_copy,
            self.act_turntable,
            self.act_reset,
            *self.view_actions.values(),
            self.act_roll_l,
            self.act_roll_r,
        ):
            a.setEnabled(has)
        self.act_invert.setChecked(self.state.display.invert)

    def _on_volume_changed(self, info: Any) -> None:
        self.setWindowTitle(f"{info.name} – FVR viewer" if info is not None else self.windowTitle())
        self.canvas.set_orientation_known(info is None or info.orientation_known)
        self._update_actions()

    def _on_cursor_moved(self, where: dict | None) -> None:
        info = self.state.info
        if where is None or info is None:
            self.cursor_label.setText("")
            return
        x, y, z = where["world"]
        units = f"{info.units}·mm" if info.units else "value·mm"
        self.cursor_label.setText(
            f"pixel ({where['row']}, {where['col']})  {where['value']:.4g} {units}   LPS ({x:.1f}, {y:.1f}, {z:.1f}) mm"
        )

    # ====================================================================== view and render settings
    def set_view(self, name: str) -> None:
        """One of the six patient views."""
        self.state.set_view(name)
        self.statusBar().showMessage(f"{name.capitalize()} view", 2000)

    def reset_view(self) -> None:
        self.set_view("anterior")
        self.scheduler.zoom_to_fit()

    def set_image_size(self, size: int) -> None:
        """Final-quality image size in pixels, or 0 for auto; remembered."""
        self._settings.setValue("render/image_size", int(size))
        for act in self._size_actions:
            act.setChecked(act.data() == int(size))
        self.scheduler.set_image_size(size)

    def set_antialias(self, on: bool) -> None:
        """Suppress ringing in the frames from now on; remembered."""
        self.act_antialias.setChecked(bool(on))
        if not self._scripted:
            self._settings.setValue("render/antialias", "true" if on else "false")
        self.scheduler.set_antialias(on)

    def _toggle_refine(self) -> None:
        on = self.act_refine.isChecked()
        self._settings.setValue("render/refine", "true" if on else "false")
        self.scheduler.set_refine(on)

    def screenshot(self) -> QPixmap:
        """The whole window as shown, including the GL canvas and its annotations."""
        pixmap = self.grab()
        painter = QPainter(pixmap)
        try:
            painter.drawImage(self.canvas_container.mapTo(self, QPoint(0, 0)), self.canvas.grab_image())
        finally:
            painter.end()
        return pixmap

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

    # ============================================================================ drag and drop
    def dragEnterEvent(self, event: QDragEnterEvent) -> None:
        if event.mimeData().hasUrls() and any(u.isLocalFile() for u in event.mimeData().urls()):
            event.acceptProposedAction()
        else:
            event.ignore()

    def dropEvent(self, event: QDropEvent) -> None:
        paths = [u.toLocalFile() for u in event.mimeData().urls() if u.isLocalFile()]
        if paths:
            event.acceptProposedAction()
            self.opener.open_path(paths[0])

    # ================================================================================== closing
    def keyPressEvent(self, event: QKeyEvent) -> None:
        # keyboards (or platforms) where Shift+] reaches Qt only as '}' do not match the "Shift+]" shortcut
        braces = {Qt.Key.Key_BraceLeft: 0, Qt.Key.Key_BraceRight: 1}
        if event.key() in braces and self.state.info is not None:
            self._more_threshold_actions[braces[Qt.Key(event.key())]].trigger()
            event.accept()
            return
        super().keyPressEvent(event)

    def closeEvent(self, event: QCloseEvent) -> None:
        if not self._scripted:
            self._settings.setValue("window/geometry", self.saveGeometry())
            self._settings.setValue("window/state", self.saveState())
        # a load in progress may take seconds to notice its cancel: the window goes at once, not frozen meanwhile
        self.hide()
        QApplication.processEvents(QEventLoop.ProcessEventsFlag.ExcludeUserInputEvents)
        self.scheduler.stop()
        self.navigator.shutdown()
        self.service.shutdown()
        super().closeEvent(event)
