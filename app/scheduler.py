"""RenderScheduler: between the view model and the render service; decides which frame to ask for and when.

It owns the timing (previews during a rotation drag, the final frame once the view settles, the background
refinement after that), the estimate throttle and the auto window, and hands frames to the canvas. Whether a
transfer-function change is only a reweight is the renderer's business: it keeps the current view's images
(:class:`fvr_core.View`), so a new transfer function always asks for a final frame of the current view.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from PySide6.QtCore import QObject, QTimer, Signal

from fvr_core import Frame, RenderRequest, TransferFunction
from fvr_core.display import auto_window
from fvr_core.effects import Effects, EffectsFrame, EffectsRequest

from .canvas import ImageCanvas
from .jobs import FailureKind, VolumeInfo
from .model import ViewModel
from .panels import PanelSync
from .service import RenderService
from .trackball import Trackball

__all__ = ["RenderScheduler", "SETTLE_MS", "REFINE_MS", "ESTIMATE_MS"]

SETTLE_MS = 100  # final quality this long after the last drag event
REFINE_MS = 500  # refine the transfer function this long after the view settled
ESTIMATE_MS = 150  # error estimates during a drag at most this often


class RenderScheduler(QObject):
    """Turns model changes into render requests and frames into pixels.

    ``image_size`` (0: auto, see :meth:`render_size`), ``antialias`` and ``refine_enabled`` are the render
    settings; the window persists them.

    Signals
    -------
    frame_displayed(object)
        A Frame was handed to the canvas.
    view_settled(object)
        A final-quality Frame of the current state is shown and nothing more is coming (with refinement on:
        the refined frame, or the final one if refinement is impossible).
    render_failed(str)
        A frame or a refinement failed (the message reads well alone).
    refine_failed(str)
        The refinement failed; it is turned off (``refine_enabled`` is False now).
    notice(str, int)
        A status-bar message and its duration in ms.
    """

    frame_displayed = Signal(object)
    view_settled = Signal(object)
    render_failed = Signal(str)
    refine_failed = Signal(str)
    notice = Signal(str, int)

    def __init__(
        self,
        model: ViewModel,
        service: RenderService,
        canvas: ImageCanvas,
        trackball: Trackball,
        panels: PanelSync,
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self._model, self._service, self._canvas = model, service, canvas
        self._trackball, self._panels = trackball, panels
        self.frame: Frame | None = None
        self.image_size = 0
        self.antialias = True  # the window sets it from the settings
        self.refine_enabled = True
        #: the effects to draw (a callable giving fvr_core.effects.Effects; None: the grey transfer function only)
        self.effects: Callable[[], Effects] | None = None
        self._last_estimate_request = 0.0
        self._settle_timer = QTimer(self, singleShot=True, interval=SETTLE_MS)
        self._refine_timer = QTimer(self, singleShot=True, interval=REFINE_MS)
        self._settle_timer.timeout.connect(lambda: self._request_render("final"))
        self._refine_timer.timeout.connect(self._on_refine_due)
        model.rotation_changed.connect(self._on_rotation_changed)
        model.rotation_change_finished.connect(self._on_rotation_change_finished)
        model.transfer_changed.connect(self._on_transfer_changed)
        model.transfer_change_finished.connect(self._on_transfer_change_finished)
        model.volume_changed.connect(self._on_volume_changed)
        # the canvas follows the display settings straight from the model (the auto window changes every frame)
        model.display_changed.connect(lambda d: canvas.set_window(*d.window))
        model.display_changed.connect(lambda d: canvas.set_invert(d.invert))
        service.frame_ready.connect(self._on_frame_ready)
        service.render_failed.connect(self._on_render_failed)
        canvas.zoom_finished.connect(self._on_zoom_finished)

    @property
    def canvas(self) -> ImageCanvas:
        """The canvas the frames are shown on (its zoom and pan say what part of the image is visible)."""
        return self._canvas

    # ---------------------------------------------------------------------------------------- requests
    def _request_render(self, quality: str, dragging: bool = False) -> None:
        """Ask for a frame of the current state; during a drag the error estimate is refreshed at most every
        ESTIMATE_MS (it costs the render thread a few ms per frame)."""
        if self._model.info is None:
            return
        self._refine_timer.stop()
        req = self._request(quality)
        now = time.perf_counter()
        estimate = not dragging or now - self._last_estimate_request >= ESTIMATE_MS / 1000.0
        if estimate and quality == "final":
            self._last_estimate_request = now
        self._service.request(req, estimate=estimate)

    def _request(self, quality: str) -> RenderRequest:
        """The request of the current state: with the effects (``effects``, app.effects_panel) where any is on."""
        req = self._model.to_request(quality, self.render_size(), self.antialias)
        effects = self.effects() if self.effects is not None else None
        if effects is None or not effects.active:
            return req
        return EffectsRequest(req.rotation, req.transfer, quality, req.image_size, req.antialias, effects=effects)

    def effects_changed(self, finished: bool) -> None:
        """The colour classes, depth cue or shading changed: a final frame of the view (a drag skips the
        estimate)."""
        self._panels.mark_dirty()
        self._request_render("final", dragging=not finished)

    def redraw(self) -> None:
        """Render the current state again at final quality."""
        self._request_render("final")

    def _on_rotation_changed(self, _rotation: np.ndarray) -> None:
        self._request_render("preview")
        self._settle_timer.start()

    def _on_rotation_change_finished(self, _rotation: np.ndarray) -> None:
        self._settle_timer.stop()
        self._request_render("final")

    def _on_transfer_changed(self, _tf: TransferFunction, finished: bool = False) -> None:
        self._panels.mark_dirty()  # the info line follows with the next frame
        # the view is fixed: its first final frame slices the spectra once (unless the renderer still holds this
        # view's images), every further one is a weighted sum, about a millisecond
        self._request_render("final", dragging=not finished)

    def _on_transfer_change_finished(self, tf: TransferFunction) -> None:
        self._on_transfer_changed(tf, finished=True)

    def _on_volume_changed(self, info: VolumeInfo | None) -> None:
        if info is None:
            self.frame = None
            self._canvas.set_frame(None)

    # ------------------------------------------------------------------------------------------ frames
    def _on_frame_ready(self, frame: Frame) -> None:
        self.frame = frame
        # an image that keeps nothing is pure truncation leak: fitting the window to it would show ringing as data
        if self._model.display.auto_window and not self._model.keeps_nothing(frame.transfer):
            self._model.set_display(window=auto_window(frame.image), finished=False)
        self._canvas.set_frame(frame)
        self._panels.frame_shown(frame)  # in the same window flush as the frame
        self.frame_displayed.emit(frame)
        if self.matches_state(frame) and frame.quality == "final" and self._service.idle:
            refined = self._service.is_refined(frame)
            if self.refine_enabled and not refined and self._model.info is not None:
                self._refine_timer.start()
            else:
                if refined:
                    self.notice.emit("Refined: no transfer-function error left (the readout shows what remains)", 4000)
                self.view_settled.emit(frame)
            self._canvas.set_info_text(self._panels.info_line())

    def matches_state(self, frame: Frame) -> bool:
        """Whether ``frame`` shows the current rotation, transfer function and ringing setting."""
        effects = self.effects() if self.effects is not None else None
        want = effects if effects is not None and effects.active else None
        shown = frame.effects if isinstance(frame, EffectsFrame) else None
        return (
            shown == want
            and frame.antialiased == self.antialias
            and self._model.shows(frame.geometry.rotation, frame.transfer)
        )

    def is_settled(self) -> bool:
        """Whether the final frame of the current state is shown and no render is due."""
        frame = self.frame
        return (
            frame is not None
            and self._service.idle
            and self.matches_state(frame)
            and frame.quality == "final"
            and not self._settle_timer.isActive()
        )

    def _on_refine_due(self) -> None:
        if self._model.info is None or not self._service.idle or self._trackball.dragging:
            return
        req = self._request("final")
        if self._service.refine(req):
            self.notice.emit("Refining: making this transfer function exact…", 0)

    def _on_render_failed(self, _request_id: int, message: str, kind: FailureKind) -> None:
        if kind is FailureKind.REFINE:
            self.refine_enabled = False
            self.refine_failed.emit(message)
            if self.frame is not None:
                self.view_settled.emit(self.frame)
        self.render_failed.emit(message)

    def set_auto_window(self, on: bool) -> None:
        """Fit the grey window to every frame from now on (at once to the current one), or keep it as it is."""
        frame = self.frame
        if on and frame is not None and not self._model.keeps_nothing(frame.transfer):
            self._model.set_display(window=auto_window(frame.image), auto_window=True)
        else:
            self._model.set_display(auto_window=bool(on))

    # ---------------------------------------------------------------------------------------- settings
    def set_image_size(self, size: int) -> None:
        """Final-quality image size in pixels, or 0 for auto (see :meth:`render_size`); previews render half."""
        self.image_size = int(size)
        self.redraw()

    def set_antialias(self, on: bool) -> None:
        """Suppress ringing (fvr_core.antialias) in the frames from now on; the current view is drawn again."""
        self.antialias = bool(on)
        self._request_render("final")

    def set_refine(self, on: bool) -> None:
        self.refine_enabled = bool(on)
        if self.refine_enabled and self.frame is not None:
            self._refine_timer.start()

    def build_size(self) -> int:
        """The image size a new renderer is made for (its default and planned FFTs): the chosen size, or 256
        under auto (frames then ask for their own size, see :meth:`render_size`)."""
        return self.image_size or 256

    def render_size(self) -> int:
        """The final image's size in pixels: the chosen one, or (auto) the data's resolution over the field of
        view (pixels as fine as the finest voxel spacing) but no finer than the screen shows the image at the
        current zoom, 128..1536 pixels."""
        info = self._model.info
        if self.image_size > 0 or info is None:
            return self.build_size()
        data = info.field_of_view / max(min(info.spacing), 1e-9)
        screen = self._canvas.image_side_device_pixels()
        size = int(np.clip(min(data, screen if screen > 0 else data), 128, 1536))
        return size + size % 2

    def _on_zoom_finished(self) -> None:
        """Auto resolution follows the zoom: a new final frame when the size it asks for changed."""
        if self.image_size == 0 and self.frame is not None and self._model.info is not None:
            if self.frame.quality == "final" and self.frame.geometry.shape[0] != self.render_size():
                self.redraw()

    def zoom_to_fit(self) -> None:
        """Zoom and pan so the object (its box, as seen in the current view) fills the image area."""
        info = self._model.info
        if info is not None and info.content is not None and info.center is not None:
            r = self._model.rotation
            rel = info.content - info.center
            u, v = rel @ r[:, 0], rel @ r[:, 1]
            self._canvas.set_fit_region(
                (0.5 * (u.max() + u.min()), 0.5 * (v.max() + v.min())),
                (u.max() - u.min(), v.max() - v.min()),
                info.field_of_view,
            )
        self._canvas.zoom_to_fit()

    def stop(self) -> None:
        """No more frames are asked for (the window closes)."""
        self._settle_timer.stop()
        self._refine_timer.stop()
