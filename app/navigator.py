"""NavigatorPane: the dockable 3-D view beside the X-ray (pyvistaqt): the volume's box with patient axes, the
threshold surface, the X-ray's viewing direction and image plane, and the crop box.

One rotation state: the ViewModel's. The pane's camera follows it (the camera looks along the view's direction,
its up is the image's up), and a drag in the pane writes the camera's rotation back into the model as the
trackball does (``finished=False`` while dragging, ``True`` at the release). With "Link camera" off the camera
is free, and the view arrow and image plane show where the X-ray looks from.

While either view turns (or the threshold is dragged) the pane draws each surface's level of detail (a
decimated copy the surface thread made, about 6 000 triangles), and the full surface once the view rests: a frame
in software GL costs about 0.5 ms per thousand triangles. The translucent band of a soft edge (its outer end) is
always drawn from its level of detail.

Nothing is built while the pane is hidden: pyvista is imported and the VTK window made on the first show, and a
hidden pane follows no signal. Without OpenGL (or VTK) the pane says so and the X-ray works as before.
"""

from __future__ import annotations

import gc
import itertools
import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from PySide6.QtCore import QEvent, Qt, QThread, QTimer, Signal
from PySide6.QtWidgets import (
    QApplication,
    QCheckBox,
    QDockWidget,
    QDoubleSpinBox,
    QGridLayout,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

from .jobs import VolumeInfo
from .model import ViewModel
from .surface_worker import SurfaceRequest, SurfaceWorker, surface_levels

__all__ = ["NavigatorPane", "camera_from_rotation", "rotation_from_camera"]

#: patient letters at the centres of the box's faces: world (LPS) axis and sign
_FACE_LETTERS = (("L", 0, 1.0), ("R", 0, -1.0), ("P", 1, 1.0), ("A", 1, -1.0), ("S", 2, 1.0), ("I", 2, -1.0))
#: the threshold must rest this long (ms) during a drag before the pane builds its surface
SURFACE_REST_MS = 300
#: while the X-ray is dragged the pane's camera follows every rotation, and the pane is drawn at most this often (ms)
RENDER_INTERVAL_MS = 250
#: while the view (or the threshold) moves the pane draws each surface's level of detail (about
#: surface_worker.LOD_TRIANGLES triangles); the full surface once it has rested this long (ms), or at a release
DETAIL_REST_MS = 400
#: a frame of the pane waits while the X-ray paints (``xray_busy``), at most this long (ms), checking every
#: POSTPONE_STEP_MS
MAX_POSTPONE_MS = 100
POSTPONE_STEP_MS = 2


def camera_from_rotation(rotation: np.ndarray, focal: np.ndarray, distance: float) -> tuple:
    """(position, focal point, view up) of a camera looking along the view ``rotation``'s third column at
    ``focal`` from ``distance`` mm, its up the image's up (minus the second column): what the X-ray shows."""
    r = np.asarray(rotation, float)
    f = np.asarray(focal, float)
    return f - distance * r[:, 2], f, -r[:, 1]


def rotation_from_camera(position: Any, focal: Any, view_up: Any) -> np.ndarray:
    """The view rotation (columns: image right, image down, viewing direction) of a camera."""
    z = np.asarray(focal, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    up = np.asarray(view_up, float)
    y = -(up - np.dot(up, z) * z)
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z])


class NavigatorPane(QDockWidget):
    """The 3-D pane (a dock widget) and its controller.

    Parameters
    ----------
    model : ViewModel
        The view's one state; the pane follows it and writes rotations into it.
    crop : callable
        ``crop(bounds_mm)`` builds the spectra of a world box ((3, 2) LPS mm; None: the whole volume) in the
        background (``OpenController.crop``).

    Signals
    -------
    surface_built(object)
        The levels of the surfaces now shown (after a background build).
    table_proposed(object)
        The crop bounds (3, 2) "Remove table" proposes (None: no table found).
    """

    surface_built = Signal(object)
    table_proposed = Signal(object)
    _build_requested = Signal(object)

    def __init__(
        self,
        model: ViewModel,
        crop: Callable[[Any], None],
        parent: QWidget | None = None,
        xray_busy: Callable[[], bool] | None = None,
    ) -> None:
        super().__init__("3-D navigator", parent)
        #: whether the X-ray's canvas paints now or has just painted (ImageCanvas.paint_busy): a frame of the pane
        #: then waits a turn of the event loop, so that the two never make one stall together
        self._xray_busy = xray_busy or (lambda: False)
        self._postponed_since: float | None = None
        self._frame_end = -math.inf  # perf_counter() at the end of the pane's last frame
        self.setObjectName("navigator_dock")
        self._model = model
        self._crop = crop
        self.plotter: Any = None  # the pyvistaqt QtInteractor, made on the first show
        self.unavailable = ""  # why there is no 3-D view (no OpenGL, no VTK), once tried
        self._syncing = False
        self._placing = False
        self._info: VolumeInfo | None = None
        self._scene_info: VolumeInfo | None = None
        self._actors: dict[str, Any] = {}
        self._box_widget: Any = None
        self._ids = itertools.count(1)
        self._in_flight: SurfaceRequest | None = None
        self._pending: SurfaceRequest | None = None
        self._table_id = 0
        self.shown_levels: tuple[float, ...] = ()
        self.surface_builds = 0
        self._thread: QThread | None = None
        self._worker: SurfaceWorker | None = None
        self._render_timer = QTimer(self)
        self._render_timer.setSingleShot(True)
        self._render_timer.timeout.connect(self._render_now)
        self._last_render = 0.0
        self._moving = False  # the view or the threshold moves: the pane draws the levels of detail
        #: a surface that was built while the view moved, shown when it rests: (request, surfaces)
        self._deferred: tuple[SurfaceRequest, list] | None = None
        self._lod_of: dict[str, str] = {}  # full surface's actor name -> its level of detail's
        self._detail_timer = QTimer(self)
        self._detail_timer.setSingleShot(True)
        self._detail_timer.setInterval(DETAIL_REST_MS)
        self._detail_timer.timeout.connect(self._rested)
        #: milliseconds of each frame the pane's VTK window drew, whoever asked (the GUI thread's stall for a
        #: frame in software GL), and the GUI thread's CPU time in it (what a busy machine inflates less: llvmpipe
        #: shades the vertices in the calling thread); the latest 1000, for benchmarks/bench_gui.py and the tests
        self.render_ms: deque[float] = deque(maxlen=1000)
        self.render_cpu_ms: deque[float] = deque(maxlen=1000)
        self._frame_start = (0.0, 0.0)
        self._rest = QTimer(self)
        self._rest.setSingleShot(True)
        self._rest.setInterval(SURFACE_REST_MS)
        self._rest.timeout.connect(self._request_surface)

        body = QWidget()
        self._layout = QVBoxLayout(body)
        self._layout.setContentsMargins(2, 2, 2, 2)
        self._placeholder = QLabel("The 3-D view is made when this pane is shown.")
        self._placeholder.setWordWrap(True)
        self._placeholder.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self._layout.addWidget(self._placeholder, 1)
        self.link = QCheckBox("Link camera to the X-ray")
        self.link.setChecked(True)
        self.link.setToolTip("On: the 3-D camera looks as the X-ray does, and turning either turns both")
        self.link.toggled.connect(self._on_link_changed)
        self.edit_box = QCheckBox("Edit the crop box in 3-D")
        self.edit_box.setToolTip(
            "On: drag the box's handles to crop (the view turns when dragged outside the box); off: drag turns"
        )
        self.edit_box.toggled.connect(self._on_edit_box_changed)
        row = QHBoxLayout()
        row.addWidget(self.link)
        row.addWidget(self.edit_box)
        self._layout.addLayout(row)
        grid = QGridLayout()
        self.fields: list[QDoubleSpinBox] = []
        for row, axis in enumerate("xyz"):
            grid.addWidget(QLabel(f"{axis} ({'LPS'[row]}) mm"), row, 0)
            for col in range(2):
                box = QDoubleSpinBox()
                box.setRange(-1e6, 1e6)
                box.setDecimals(1)
                box.setKeyboardTracking(False)
                box.setToolTip(f"crop box: {'lowest' if col == 0 else 'highest'} world {axis} of the voxels kept")
                box.editingFinished.connect(self._on_fields_edited)
                grid.addWidget(box, row, 1 + col)
                self.fields.append(box)
        self._layout.addLayout(grid)
        buttons = QHBoxLayout()
        self.apply_button = QPushButton("Apply crop")
        self.apply_button.setToolTip("Project only the voxels in the box (spectra built in the background)")
        self.apply_button.clicked.connect(self.apply_crop)
        self.table_button = QPushButton("Remove table")
        self.table_button.setToolTip("Find the patient table behind the body and propose a box without it")
        self.table_button.clicked.connect(self.propose_table_crop)
        self.uncrop_button = QPushButton("Whole volume")
        self.uncrop_button.clicked.connect(lambda: self._crop(None))
        for b in (self.apply_button, self.table_button, self.uncrop_button):
            buttons.addWidget(b)
        self._layout.addLayout(buttons)
        self.status = QLabel("")
        self.status.setWordWrap(True)
        self._layout.addWidget(self.status)
        body.setMinimumWidth(380)
        self.setWidget(body)

        model.volume_changed.connect(self._on_volume_changed)
        model.rotation_changed.connect(lambda r: self._on_rotation_changed(r, live=True))
        model.rotation_change_finished.connect(self._on_rotation_changed)
        model.transfer_changed.connect(self._on_transfer_dragged)
        model.transfer_change_finished.connect(lambda _tf: self._request_surface())
        self.visibilityChanged.connect(self._on_visibility_changed)
        self._set_enabled()

    # ================================================================================== set-up
    def _active(self) -> bool:
        """Whether the pane is shown and has its 3-D view (else it does nothing at all)."""
        return self.plotter is not None and self.isVisible()

    def _on_transfer_dragged(self, _transfer: Any) -> None:
        if self._active():
            self._moved()
            self._rest.start()

    def _on_visibility_changed(self, visible: bool) -> None:
        if not visible:
            self._rest.stop()
            return
        if self.plotter is None and not self.unavailable:
            self._make_plotter()
        if self._active():
            self._sync_scene()

    def _make_plotter(self) -> None:
        holder: QWidget | None = None
        try:
            from pyvistaqt import QtInteractor

            # the 3-D view in a native child window of its own: a QOpenGLWidget among the main window's widgets
            # turns the whole window into an OpenGL-composed one, and every repaint of a slider, label or the
            # histogram then composed the full window in software GL (llvmpipe took 0.3 of the 2 cores more during
            # a threshold drag, and the GUI thread's longest stall went from 24-30 to 53-66 ms on the head CT
            # while the pane drew nothing)
            # (its siblings stay alien: made native too, the central widget's new window covered the X-ray's)
            QApplication.setAttribute(Qt.ApplicationAttribute.AA_DontCreateNativeWidgetSiblings)
            holder = QWidget(self.widget())
            holder.setAttribute(Qt.WidgetAttribute.WA_NativeWindow)
            holder_layout = QVBoxLayout(holder)
            holder_layout.setContentsMargins(0, 0, 0, 0)
            plotter = QtInteractor(holder, auto_update=False)
            holder_layout.addWidget(plotter)
            plotter.set_background("#202428")
            plotter.enable_parallel_projection()
            plotter.ren_win.SetMultiSamples(0)  # 4x MSAA made a software-GL frame 4x slower (115 vs 31 ms)
            # the band's one translucent surface over the opaque ones is drawn with plain blending: VTK's default
            # order-independent translucency (float targets and a compositing pass) drew the same pixels (mean
            # difference 0.01 of 255) and cost 10-15 % more of a soft edge's frame on the head CT
            plotter.renderer.SetUseOIT(False)
            plotter.add_axes(xlabel="L", ylabel="P", zlabel="S")
        except Exception as exc:  # no VTK, no OpenGL context: say so, the X-ray is unaffected
            if holder is not None:
                holder.deleteLater()
            self.unavailable = f"No 3-D view: {exc}. The X-ray works without it."
            self._placeholder.setText(self.unavailable)
            return
        self.plotter = plotter
        self._layout.replaceWidget(self._placeholder, holder)
        self._placeholder.hide()
        ren_win: Any = plotter.ren_win
        ren_win.AddObserver("StartEvent", lambda *_: self._frame_started())
        ren_win.AddObserver("EndEvent", lambda *_: self._frame_ended())
        iren = plotter.iren.interactor
        style = iren.GetInteractorStyle()
        # during a drag in the pane VTK would draw on every mouse move (and pyvistaqt's paint once more: 20-35 ms
        # of the GUI thread each in software GL); the pane draws on its own schedule then (_render_later)
        style.AddObserver("StartInteractionEvent", lambda *_: iren.SetEnableRender(False))
        style.AddObserver("InteractionEvent", lambda *_: self._on_camera_moved(False))
        style.AddObserver("EndInteractionEvent", lambda *_: self._on_camera_moved(True))
        plotter.installEventFilter(self)
        self._thread = QThread()
        self._thread.setObjectName("fvr-surface")
        self._worker = SurfaceWorker()
        self._worker.moveToThread(self._thread)
        self._build_requested.connect(self._worker.build)
        self._worker.built.connect(self._on_built)
        self._worker.table_found.connect(self._on_table_found)
        self._worker.failed.connect(self._on_failed)
        self._thread.start()
        # VTK's and pyvista's objects (2e5, imported now, never garbage) join the start-up's in the permanent
        # generation: each full collection in the GUI thread traversed them, 120-135 ms a time with the pane open
        gc.collect()
        gc.freeze()

    def _frame_started(self) -> None:
        self._frame_start = (time.perf_counter(), time.thread_time())

    def _frame_ended(self) -> None:
        wall, cpu = self._frame_start
        self._frame_end = time.perf_counter()
        self.render_ms.append(1e3 * (self._frame_end - wall))
        self.render_cpu_ms.append(1e3 * (time.thread_time() - cpu))

    def eventFilter(self, obj: Any, event: QEvent) -> bool:
        if obj is self.plotter and event.type() == QEvent.Type.Resize:
            self._render_later()  # a new size needs a new frame (a paint only shows the last one)
        return False

    def shutdown(self) -> None:
        """Stop the surface thread and close the VTK window (the main window closes)."""
        self._rest.stop()
        if self._thread is not None:
            self._thread.quit()
            self._thread.wait(5000)
            self._thread = None
        if self.plotter is not None:
            self.plotter.close()
            self.plotter = None

    # ================================================================================== the scene
    def _on_volume_changed(self, info: VolumeInfo | None) -> None:
        self._info = info
        crop = None if info is None else info.crop
        self.status.setText("" if crop is None else "Projecting the crop: " + _describe_crop(crop))
        self._set_enabled()
        if self._active():
            self._sync_scene()

    def _set_enabled(self) -> None:
        has = self._info is not None and self._info.coarse is not None
        for w in (*self.fields, self.apply_button, self.table_button, self.uncrop_button):
            w.setEnabled(has)
        self.uncrop_button.setEnabled(has and self._info is not None and self._info.crop is not None)

    def _sync_scene(self) -> None:
        """Bring a shown pane up to date with the model (after a show or a new volume)."""
        info = self._info
        if info is not self._scene_info:
            self._scene_info = info
            self._build_scene(info)
        self._on_rotation_changed(self._model.rotation)
        if info is not None and surface_levels(self._model.transfer) != self.shown_levels:
            self._request_surface()

    def _build_scene(self, info: VolumeInfo | None) -> None:
        import pyvista as pv

        p = self.plotter
        for name in list(self._actors):
            p.remove_actor(self._actors.pop(name), render=False)
        self._lod_of = {}
        if self._box_widget is not None:
            p.clear_box_widgets()
            self._box_widget = None
        self.shown_levels = ()
        if info is None or info.full_box_mm is None:
            self._render_later()
            return
        full = np.asarray(info.full_box_mm, float)
        lo, hi = full[:, 0], full[:, 1]
        outline = pv.Box(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])).outline()
        self._actors["box"] = p.add_mesh(outline, color="#8899aa", line_width=1, render=False)
        centre = 0.5 * (lo + hi)
        points, labels = [], []
        for letter, axis, sign in _FACE_LETTERS:
            pt = centre.copy()
            pt[axis] = hi[axis] if sign > 0 else lo[axis]
            points.append(pt)
            labels.append(letter)
        self._actors["letters"] = p.add_point_labels(
            np.array(points),
            labels,
            font_size=16,
            text_color="#ffd060",
            shape=None,
            show_points=False,
            always_visible=True,
            render=False,
        )
        # the view arrow comes from the source side and the image plane (the part that holds the object) lies
        # behind it; made once in camera coordinates and placed by the view's pose (_on_rotation_changed)
        e = self._extent()
        arrow = pv.Arrow(start=(0, 0, -e), direction=(0, 0, 1), scale=0.45 * e, tip_radius=0.06, shaft_radius=0.02)
        plane = pv.Plane(center=(0, 0, 0.6 * e), direction=(0, 0, 1), i_size=e, j_size=e).extract_feature_edges(
            boundary_edges=True, feature_edges=False, manifold_edges=False
        )
        self._actors["arrow"] = p.add_mesh(arrow, color="#ff7040", render=False, reset_camera=False)
        self._actors["plane"] = p.add_mesh(plane, color="#ff7040", line_width=2, render=False, reset_camera=False)
        shown = self._shown_box(info)
        self._placing = True  # pyvista calls back once when it places the widget: that is no user's move
        self._box_widget = p.add_box_widget(
            self._on_box_moved,
            bounds=tuple(shown.ravel()),
            rotation_enabled=False,
            color="#40c0ff",
            factor=1.0,
            interaction_event="end",
        )
        self._placing = False
        self._box_widget.AddObserver("InteractionEvent", lambda *_: self._on_box_dragged())
        self._box_widget.AddObserver("EndInteractionEvent", lambda *_: self._rested())
        if not self.edit_box.isChecked():
            self._box_widget.Off()
        self._set_fields(shown)
        if info.crop is not None:  # the box projected now, inside the volume's
            c = shown
            crop_box = pv.Box(bounds=(c[0, 0], c[0, 1], c[1, 0], c[1, 1], c[2, 0], c[2, 1])).outline()
            self._actors["crop"] = p.add_mesh(crop_box, color="#40c0ff", line_width=2, render=False)
        p.camera.parallel_scale = 0.6 * self._extent()  # the object fills the pane

    def _shown_box(self, info: VolumeInfo) -> np.ndarray:
        """The world box of the voxels now projected (the crop, or the whole volume)."""
        if info.affine is None:
            return np.asarray(info.full_box_mm, float)
        n = np.asarray(info.shape) - 1
        corners = np.array([[n[a] * ((c >> a) & 1) for a in range(3)] for c in range(8)], float)
        w = corners @ info.affine[:3, :3].T + info.affine[:3, 3]
        return np.stack([w.min(axis=0), w.max(axis=0)], axis=1)

    def _extent(self) -> float:
        """Diagonal (mm) of the box holding the object (not the air around it), else of the volume."""
        info = self._info
        if info is None or info.full_box_mm is None:
            return 1.0
        if info.content is not None:
            return float(np.linalg.norm(np.ptp(np.asarray(info.content, float), axis=0)))
        return float(np.linalg.norm(np.ptp(np.asarray(info.full_box_mm, float), axis=1)))

    def _focal(self) -> np.ndarray:
        info = self._info
        if info is None or info.full_box_mm is None:
            return np.zeros(3)
        if info.center is not None:
            return np.asarray(info.center, float)
        return np.asarray(info.full_box_mm, float).mean(axis=1)

    # ================================================================================== rotation
    def _on_rotation_changed(self, rotation: np.ndarray, live: bool = False) -> None:
        """The camera (linked) and the view's arrow and plane follow the model's rotation at once; the pane is
        drawn again soon (``live``: a drag, at most every RENDER_INTERVAL_MS)."""
        if not self._active() or self._syncing:
            return
        r = np.asarray(rotation, float)
        info = self._info
        extent = self._extent()
        focal = self._focal()
        if self.link.isChecked():
            # outside the whole volume's box, whatever the object's size (parallel projection: no perspective)
            full = np.ptp(np.asarray(info.full_box_mm, float), axis=1) if info is not None else np.ones(3)
            distance = 2.0 * float(np.linalg.norm(full)) + 2.0 * extent
            position, focal_pt, up = camera_from_rotation(r, focal, distance)
            cam = self.plotter.camera
            self._syncing = True
            try:
                cam.position, cam.focal_point, cam.up = tuple(position), tuple(focal_pt), tuple(up)
                cam.clipping_range = (1e-3 * distance, 3.0 * distance)
            finally:
                self._syncing = False
        # while the view turns, only the pane's own schedule draws (a paint shows the last frame): pyvistaqt's
        # paint would draw each frame twice
        self.plotter.iren.interactor.SetEnableRender(not live)
        if live:
            self._moved()
        else:
            self._rested()
        pose = np.eye(4)  # camera coordinates (right, down, along the view) -> world
        pose[:3, :3], pose[:3, 3] = r, focal
        for name in ("arrow", "plane"):
            if name in self._actors:
                self._actors[name].user_matrix = pose
        self._render_later(live)

    def _render_later(self, live: bool = False) -> None:
        """Render the pane soon; during a drag (``live``) at most every RENDER_INTERVAL_MS: a drag of the X-ray
        sends 60 rotations a second, and a frame of the pane in software GL (llvmpipe) takes the GUI thread
        8-10 ms with the levels of detail drawn while moving (20-25 ms with the head CT's full 36 000-triangle
        surface, twice that on a busy machine), which the X-ray's frames must not wait for."""
        delay = 0.0
        if live:
            delay = max(0.0, RENDER_INTERVAL_MS - 1e3 * (time.perf_counter() - self._last_render))
        if self._render_timer.isActive() and self._render_timer.remainingTime() <= delay:
            return
        self._render_timer.start(int(delay))

    def _moved(self) -> None:
        """The view or the threshold moves: the pane draws the levels of detail until DETAIL_REST_MS after the
        last move (or a release)."""
        self._moving = True
        self._detail_timer.start()

    def _rested(self) -> None:
        """The view rests (a release, or DETAIL_REST_MS without a move): the full surfaces are drawn again, and a
        surface built during the move replaces the old one."""
        self._detail_timer.stop()
        if self._moving:
            self._moving = False
            if self._deferred is not None:
                self._show_surfaces(*self._deferred)
            self._render_later()

    def _show_detail(self) -> None:
        """The full surfaces at rest, their levels of detail while moving (a surface with no coarser level of
        detail is always drawn)."""
        for full, lod in self._lod_of.items():
            self._actors[full].SetVisibility(not self._moving)
            self._actors[lod].SetVisibility(self._moving)

    def _render_now(self) -> None:
        if self.plotter is not None and not self._postpone():
            self._show_detail()
            self._last_render = time.perf_counter()
            iren = self.plotter.iren.interactor
            if iren.GetEnableRender():
                self.plotter.render()
                return
            iren.SetEnableRender(True)  # a drag in the pane: this one paint draws a frame
            try:
                self.plotter.repaint()
            finally:
                iren.SetEnableRender(False)

    def quiet_left(self, quiet: float) -> float:
        """Seconds until ``quiet`` seconds have passed since the pane's last frame ended (0.0 once they have): the
        X-ray's paint waits that long after a frame of the pane, as the pane's frame waits for its paint."""
        return max(0.0, self._frame_end + quiet - time.perf_counter())

    def _postpone(self) -> bool:
        """True (and the frame asked again in POSTPONE_STEP_MS) while the X-ray paints, for at most
        MAX_POSTPONE_MS."""
        now = time.perf_counter()
        if self._postponed_since is None:
            self._postponed_since = now
        if self._xray_busy() and now - self._postponed_since < 1e-3 * MAX_POSTPONE_MS:
            self._render_timer.start(POSTPONE_STEP_MS)
            return True
        self._postponed_since = None
        return False

    def _on_camera_moved(self, finished: bool) -> None:
        """A drag in the pane moved the camera: its rotation is the view's (linked camera only)."""
        if finished:
            self.plotter.iren.interactor.SetEnableRender(True)
        if self._syncing or not self.link.isChecked():
            if finished:
                self._rested()
            else:
                self._moved()
            self._render_later(live=not finished)
            return
        cam = self.plotter.camera
        r = rotation_from_camera(cam.position, cam.focal_point, cam.up)
        self._syncing = True  # the model's echo must not move the camera under VTK's drag
        try:
            self._model.set_rotation(r, finished=finished)
        finally:
            self._syncing = False
        self._on_rotation_changed(self._model.rotation, live=not finished)  # the camera to the model's exact one

    def _on_edit_box_changed(self, on: bool) -> None:
        if self._box_widget is not None:
            self._box_widget.SetEnabled(int(on))
            self._render_later()

    def _on_link_changed(self, on: bool) -> None:
        if on and self._active():
            self._on_rotation_changed(self._model.rotation)

    def view_direction(self) -> np.ndarray:
        """The 3-D camera's direction of projection (world, unit)."""
        return np.asarray(self.plotter.camera.direction, float)

    # ================================================================================== surfaces
    def _request_surface(self) -> None:
        info = self._info
        if not self._active() or info is None or info.coarse is None or info.affine is None:
            return
        self._rest.stop()
        affine = info.affine.copy()
        affine[:3, :3] *= info.coarse_step
        req = SurfaceRequest(next(self._ids), info.coarse, affine, surface_levels(self._model.transfer))
        self._send(req)

    def _send(self, req: SurfaceRequest) -> None:
        if self._in_flight is None:
            self._in_flight = req
            self._build_requested.emit(req)
        else:
            self._pending = req  # latest wins

    def _next(self) -> None:
        self._in_flight, nxt, self._pending = None, self._pending, None
        if nxt is not None:
            self._send(nxt)

    def _on_built(self, req_id: int, surfaces: list) -> None:
        req = self._in_flight
        self._next()
        if req is None or req.id != req_id:
            return
        if self._moving:  # shown when the view rests: a new surface's first frame (its upload) is a long one
            self._deferred = (req, surfaces)
            return
        self._show_surfaces(req, surfaces)

    def _show_surfaces(self, req: SurfaceRequest, surfaces: list) -> None:
        """Replace the pane's surfaces by those built for ``req`` (dropped if the volume changed since)."""
        self._deferred = None
        if self.plotter is None or req.coarse is not getattr(self._info, "coarse", 0):
            return
        for name in [n for n in self._actors if n.startswith(("surface", "lod"))]:
            self.plotter.remove_actor(self._actors.pop(name), render=False)
        self._lod_of = {}
        for n, (_level, mesh, lod) in enumerate(surfaces):
            if mesh is None:
                continue
            outer = n == 2 or (n == 1 and self._model.transfer.mode != "window")
            look = {
                "color": "#e8dcc8" if not outer else "#6fa8dc",
                "opacity": 0.25 if outer else 1.0,
                "smooth_shading": True,  # the worker made the normals: pyvista uses them
                "render": False,
                "reset_camera": False,
            }
            if outer and lod is not None:
                # the band's outer end, a quarter opaque, is drawn from its level of detail at rest too: the
                # full one (its 44 000-87 000 triangles on the head CT) made a soft edge's frame, and its first
                # (their upload), 30-40 % dearer in software GL for a look that differs in speckles only
                self._actors[f"surface{n}"] = self.plotter.add_mesh(lod, **look)
                continue
            self._actors[f"surface{n}"] = self.plotter.add_mesh(mesh, **look)
            if lod is not None and lod is not mesh:
                self._actors[f"lod{n}"] = self.plotter.add_mesh(lod, **look)
                self._lod_of[f"surface{n}"] = f"lod{n}"
        self._show_detail()
        self.shown_levels = req.levels
        self.surface_builds += 1
        self._render_later()
        self.surface_built.emit(req.levels)

    def _on_failed(self, req_id: int, message: str) -> None:
        self._next()
        self.status.setText(f"3-D view: {message}")

    # ================================================================================== crop box
    def _set_fields(self, bounds: np.ndarray) -> None:
        for box, value in zip(self.fields, np.asarray(bounds, float).ravel()):
            box.blockSignals(True)
            box.setValue(float(value))
            box.blockSignals(False)

    def crop_bounds(self) -> np.ndarray:
        """The (3, 2) world box in the fields (LPS mm)."""
        return np.array([f.value() for f in self.fields]).reshape(3, 2)

    def _on_box_dragged(self) -> None:
        """A handle of the box widget is dragged: the pane draws coarse surfaces, at most every
        RENDER_INTERVAL_MS."""
        self._moved()
        self._render_later(live=True)

    def _on_box_moved(self, box: Any) -> None:
        """The box widget was released: its bounds go to the fields, and the crop is applied."""
        if self._placing:
            return
        b = np.asarray(box.bounds, float).reshape(3, 2)
        self._set_fields(b)
        self.apply_crop()

    def _on_fields_edited(self) -> None:
        b = self.crop_bounds()
        if self._box_widget is not None:
            self._box_widget.PlaceWidget(tuple(np.sort(b, axis=1).ravel()))
            self._render_later()

    def set_crop_bounds(self, bounds: Any) -> None:
        """Show ``bounds`` ((3, 2) LPS mm) in the fields and the box widget (not applied)."""
        b = np.asarray(bounds, float).reshape(3, 2)
        self._set_fields(b)
        self._on_fields_edited()

    def apply_crop(self) -> None:
        """Project only the voxels inside the box in the fields (spectra built in the background)."""
        b = np.sort(self.crop_bounds(), axis=1)
        info = self._info
        if info is None or info.full_box_mm is None:
            return
        half = 0.5 * np.min(info.spacing)
        whole = _covers(b, np.asarray(info.full_box_mm, float), half)
        if _covers(b, self._shown_box(info), half) and _covers(self._shown_box(info), b, half):
            return  # the voxels projected now
        self.status.setText("Building the whole volume…" if whole else "Building the spectra of the crop…")
        self._crop(None if whole else b)

    def propose_table_crop(self) -> None:
        """Run the table rule on the pane's copy of the volume in the background; the box it proposes is
        shown and applied (``table_proposed`` tells the bounds, None when there is no table)."""
        info = self._info
        if info is None or info.coarse is None or info.affine is None or self._worker is None:
            self.table_proposed.emit(None)
            return
        affine = info.affine.copy()
        affine[:3, :3] *= info.coarse_step
        self._table_id = next(self._ids)
        self.status.setText("Looking for the table…")
        self._build_requested.emit(SurfaceRequest(self._table_id, info.coarse, affine, table=True))

    def _on_table_found(self, req_id: int, found: Any) -> None:
        if req_id != self._table_id or self._info is None:
            return
        if found is None:
            self.status.setText("No table found behind the body.")
            self.table_proposed.emit(None)
            return
        b = np.sort(self.crop_bounds(), axis=1)
        b[1, 1] = min(b[1, 1], found.cut_y_mm)
        self.set_crop_bounds(b)
        self.status.setText(f"Table behind y = {found.cut_y_mm:.0f} mm cropped away.")
        self.table_proposed.emit(b)
        self.apply_crop()


def _covers(outer: np.ndarray, inner: np.ndarray, tol: float) -> bool:
    """Whether the (3, 2) box ``outer`` holds ``inner`` to within ``tol`` mm."""
    return bool(np.all(outer[:, 0] <= inner[:, 0] + tol) and np.all(outer[:, 1] >= inner[:, 1] - tol))


def _describe_crop(crop: dict) -> str:
    """The crop record as one line: the world box in mm."""
    b = crop["bounds_mm_lps"]
    return ", ".join(f"{axis} {lo:.0f}..{hi:.0f}" for axis, (lo, hi) in zip("xyz", b)) + " mm"
