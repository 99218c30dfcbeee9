"""ImageCanvas: the rendered frame as a float texture, windowed in a shader, with zoom, pan and annotations.

The frame's float32 line integrals are uploaded unchanged (GL_R32F; a colour frame's RGB image as GL_RGB32F,
one window for its three channels); window/level and inversion happen in the fragment shader, so changing
the window or showing a frame costs no per-pixel work on the CPU.
Annotations (orientation letters from the frame's rotation, a scale bar in mm, an info line) are drawn with
QPainter over the GL image.

The canvas is a QOpenGLWindow that the main window embeds with ``QWidget.createWindowContainer``, not a
QOpenGLWidget: a QOpenGLWidget makes Qt composite the whole top-level window through OpenGL on every frame
(17-20 ms of GUI-thread time per frame with software OpenGL, measured by benchmarks/bench_gui.py), while a
window of its own repaints only itself. The window never takes keyboard focus, so the main window's shortcuts
and keyboard navigation keep working; files dropped on it are passed on (``files_dropped``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from OpenGL import GL
from PySide6.QtCore import QEvent, QPointF, QRect, QRectF, Qt, QTimer, Signal
from PySide6.QtGui import QColor, QImage, QPainter
from PySide6.QtOpenGL import QOpenGLWindow

from fvr_core import Frame

from .annotations import Annotator, nice_scale_length, orientation_labels
from .canvas_input import FRAMING_SETTLE_MS, CanvasInput, embed_canvas
from .gl_setup import make_gl_objects

__all__ = ["ImageCanvas", "embed_canvas", "orientation_labels", "nice_scale_length"]


class ImageCanvas(CanvasInput, QOpenGLWindow):
    """Shows Frames; wheel zooms smoothly about the cursor, middle drag pans. Left/right drags belong to the
    Trackball, which the main window installs on this window.

    Signals
    -------
    cursor_moved(object)
        ``None`` when the cursor leaves the image, else a dict with ``row``, ``col``, ``value`` (image units)
        and ``world`` ((3,) LPS mm on the image plane through the volume centre).
    frame_shown(object)
        A Frame has been painted for the first time (its texture is on screen).
    gl_failed(str)
        OpenGL could not be initialised (message for the user).
    files_dropped(list)
        Local files were dropped on the canvas (their paths).
    zoom_finished()
        A zoom (wheel, keys or fit) has come to rest: the image's size on screen changed.
    framing_change_finished()
        The zoom and pan (:meth:`framing`) have stayed still for FRAMING_SETTLE_MS after a wheel, key, fit or
        pan gesture: one finished change (an undo step; remembered with the file).
    invert_changed(bool)
        The image is shown inverted (True) or not, from now on.
    """

    cursor_moved = Signal(object)
    frame_shown = Signal(object)
    gl_failed = Signal(str)
    files_dropped = Signal(list)
    zoom_finished = Signal()
    framing_change_finished = Signal()
    invert_changed = Signal(bool)

    FIT_FRACTION = 0.94
    #: after a paint the GUI thread is left this long (s) before other long GUI work (the 3-D pane's frames)
    #: starts: a turn of the event loop, so that input and timers are served between the two
    PAINT_QUIET_S = 0.004

    def __init__(self) -> None:
        super().__init__()
        self.setFlag(Qt.WindowType.WindowDoesNotAcceptFocus, True)
        self._frame: Frame | None = None
        self._uploaded: Frame | None = None
        self._announced: Frame | None = None
        self._paint_due = False  # update() asked for a paint that has not been swapped to the screen yet
        self._painted_at = -math.inf  # perf_counter() at the end of the last paint (its swap)
        self.frameSwapped.connect(self._swapped)
        #: seconds another long job of the GUI thread still wants left to itself before a paint (the 3-D pane's
        #: NavigatorPane.quiet_left; see paint_busy)
        self.wait_for: Callable[[float], float] = lambda quiet: 0.0
        self._paint_later = QTimer(self)
        self._paint_later.setSingleShot(True)
        self._paint_later.timeout.connect(lambda: QOpenGLWindow.update(self))
        self._window = (0.0, 1.0)
        self._invert = False
        self._zoom = 1.0
        self._target_zoom = 1.0
        self._fit_zoom = 1.0
        self._zoom_anchor = QPointF()
        self._pan = QPointF(0.0, 0.0)
        self._pan_start: QPointF | None = None
        self._placeholder = "Open a volume (Ctrl+O) or drop a file here"
        self._info_text = ""
        self._gl_ok = False
        self._gl_error = ""
        self._program = 0
        self._vao = 0
        self._vbo = 0
        self._texture = 0
        self._tex_shape: tuple[int, int, int] | None = None
        self._rgb = False  # the texture holds an RGB image (colour classes)
        self._uniforms: dict[str, int] = {}
        self._annotator = Annotator()
        self._orientation_known = True
        self._zoom_timer = QTimer(self)
        self._zoom_timer.setInterval(16)
        self._zoom_timer.timeout.connect(self._on_zoom_tick)
        self._framing_timer = QTimer(self)
        self._framing_timer.setSingleShot(True)
        self._framing_timer.setInterval(FRAMING_SETTLE_MS)
        self._framing_timer.timeout.connect(self.framing_change_finished.emit)
        self.frames_painted = 0  # distinct frames that reached the screen (benchmarks)
        self.paints = 0  # paintGL calls (tests: a resize repaints)

    # ------------------------------------------------------------------------------------ public API
    @property
    def frame(self) -> Frame | None:
        return self._frame

    @property
    def zoom(self) -> float:
        return self._target_zoom

    @property
    def pan(self) -> tuple[float, float]:
        return self._pan.x(), self._pan.y()

    def update(self, *args) -> None:  # type: ignore[override]
        """Schedule a paint (Qt's ``update``), remembered for :meth:`paint_busy`; right after a frame of the 3-D
        pane it comes PAINT_QUIET_S later (``wait_for``), so that the two never run back to back."""
        self._paint_due = True
        wait = self.wait_for(self.PAINT_QUIET_S)
        if wait > 0.0:
            if not self._paint_later.isActive():
                self._paint_later.start(max(1, math.ceil(1e3 * wait)))
            return
        super().update(*args)

    def paint_busy(self) -> bool:
        """Whether a paint is scheduled, or one ended less than PAINT_QUIET_S ago: other long work in the GUI
        thread (a frame of the 3-D pane, 8-25 ms in software GL) waits, so that it never runs back to back with
        an X-ray paint (8-12 ms) within one stall (benchmarks/bench_gui.py: the two together made the longest
        gaps while the view turned, 45-55 ms against the 50 ms target); :meth:`update` waits for it in turn."""
        if not self.isExposed():  # no paint comes while the canvas is not on screen
            return False
        return self._paint_due or time.perf_counter() - self._painted_at < self.PAINT_QUIET_S

    def set_frame(self, frame: Frame | None) -> None:
        """Show a frame (uploaded to the texture at the next paint)."""
        self._frame = frame
        self.update()

    def set_window(self, lo: float, hi: float) -> None:
        """Window in image units: ``lo`` maps to black, ``hi`` to white (before inversion)."""
        if (lo, hi) != self._window:
            self._window = (float(lo), float(hi))
            self.update()

    def set_invert(self, invert: bool) -> None:
        if bool(invert) != self._invert:
            self._invert = bool(invert)
            self.invert_changed.emit(self._invert)
            self.update()

    def set_placeholder(self, text: str) -> None:
        """Text shown while there is no frame (e.g. loading progress)."""
        if text != self._placeholder:
            self._placeholder = text
            self.update()

    def set_orientation_known(self, known: bool) -> None:
        """Patient letters at the edges (True), or the text "orientation not known" (headerless raw data)."""
        if bool(known) != self._orientation_known:
            self._orientation_known = bool(known)
            self.update()

    def set_info_text(self, text: str) -> None:
        """One line of information drawn in the top-left corner."""
        if text != self._info_text:
            self._info_text = text
            self.update()

    # -------------------------------------------------------------------------------- geometry helpers
    def rect(self) -> QRect:
        """The canvas in its own coordinates (logical pixels), as QWidget.rect()."""
        return QRect(0, 0, self.width(), self.height())

    def image_rect(self) -> QRectF:
        """The image's square on screen (logical pixels)."""
        side = self._zoom * self.FIT_FRACTION * min(self.width(), self.height())
        cx = self.width() / 2.0 + self._pan.x()
        cy = self.height() / 2.0 + self._pan.y()
        return QRectF(cx - side / 2.0, cy - side / 2.0, side, side)

    def image_side_device_pixels(self) -> float:
        """The image square's side on screen in device pixels (the display's pixels at the current zoom)."""
        return float(self.image_rect().width() * self.devicePixelRatio())

    def mm_per_screen_pixel(self) -> float | None:
        frame = self._frame
        if frame is None:
            return None
        g = frame.geometry
        return g.pixel_size * g.shape[1] / max(self.image_rect().width(), 1e-9)

    # ------------------------------------------------------------------------------------------- GL
    def initializeGL(self) -> None:
        try:
            gl = make_gl_objects()
            self._program, self._uniforms, self._vao, self._vbo, self._texture = (
                gl.program,
                gl.uniforms,
                gl.vao,
                gl.vbo,
                gl.texture,
            )
            self._tex_shape = None
            self._uploaded = None
            self._glyphs_warm = False
            self._gl_ok = True
        except Exception as exc:
            self._gl_ok = False
            self._gl_error = f"OpenGL 3.3 is needed to show images: {exc}"
            QTimer.singleShot(0, lambda: self.gl_failed.emit(self._gl_error))

    def _upload(self, frame: Frame) -> None:
        # colour classes (fvr_core.effects.EffectsFrame with an RGB image) go up as RGB32F, every other frame as
        # R32F: the grey path uploads and draws as before, its only extra being the shader's ``rgb`` uniform
        rgb = getattr(frame, "rgb", None)
        image = np.ascontiguousarray(frame.image if rgb is None else rgb, dtype=np.float32)
        rows, cols = image.shape[:2]
        internal, fmt = (GL.GL_R32F, GL.GL_RED) if rgb is None else (GL.GL_RGB32F, GL.GL_RGB)
        GL.glBindTexture(GL.GL_TEXTURE_2D, self._texture)
        GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 4)  # float rows are 4-byte aligned; QPainter's glyph cache
        # also relies on the default of 4, so never leave another value behind
        if self._tex_shape != (rows, cols, fmt):
            GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, internal, cols, rows, 0, fmt, GL.GL_FLOAT, image)
            self._tex_shape = (rows, cols, fmt)
        else:
            GL.glTexSubImage2D(GL.GL_TEXTURE_2D, 0, 0, 0, cols, rows, fmt, GL.GL_FLOAT, image)
        self._uploaded = frame
        self._rgb = rgb is not None

    def _background_grey(self) -> float:
        lo, hi = self._window
        g = float(np.clip((0.0 - lo) / max(hi - lo, 1e-12), 0.0, 1.0))
        return 1.0 - g if self._invert else g

    def resizeGL(self, w: int, h: int) -> None:
        self.update()  # a window manager sends an expose after a resize; without one (Xvfb, some VNC) none comes

    def paintGL(self) -> None:
        self.paints += 1
        frame = self._render()
        if frame is not None and frame is not self._announced:
            self._announced = frame
            self.frames_painted += 1
            self.frame_shown.emit(frame)

    def _swapped(self) -> None:
        """A paint has reached the screen: with software GL the swap is most of it (5-6 ms of 8-12 here, where
        llvmpipe rasterises and the image is copied to the X server)."""
        self._paint_due = False
        self._painted_at = time.perf_counter()

    def grab_image(self) -> QImage:
        """The canvas as shown (image and annotations), painted afresh into the back buffer and read back."""
        if self.context() is None or not self.isExposed():
            return QImage()
        self.makeCurrent()
        self._render()
        image = self.grabFramebuffer()
        self.doneCurrent()
        return image

    def _render(self) -> Frame | None:
        frame = self._frame
        bg = self._background_grey() if frame is not None else 0.08
        GL.glClearColor(bg, bg, bg, 1.0)
        GL.glClear(GL.GL_COLOR_BUFFER_BIT)
        if self._gl_ok and frame is not None:
            if self._uploaded is not frame:
                self._upload(frame)
            self._draw_quad()
        painter = QPainter(self)
        try:
            painter.setRenderHint(QPainter.RenderHint.Antialiasing)
            painter.setRenderHint(QPainter.RenderHint.TextAntialiasing)
            self._draw_overlay(
                painter,
                self.width(),
                self.height(),
                frame,
                self.image_rect(),
                self._info_text,
                self._placeholder,
                "" if self._gl_ok else self._gl_error,
                self.mm_per_screen_pixel(),
                bg,
            )
        finally:
            painter.end()
        return frame

    def _draw_quad(self) -> None:
        dpr = self.devicePixelRatio()
        w, h = max(1, self.width()), max(1, self.height())
        GL.glViewport(0, 0, int(w * dpr), int(h * dpr))
        rect = self.image_rect()
        x0, x1 = 2.0 * rect.left() / w - 1.0, 2.0 * rect.right() / w - 1.0
        y0, y1 = 1.0 - 2.0 * rect.top() / h, 1.0 - 2.0 * rect.bottom() / h  # top, bottom in NDC
        quad = np.array([x0, y0, 0.0, 0.0, x1, y0, 1.0, 0.0, x0, y1, 0.0, 1.0, x1, y1, 1.0, 1.0], dtype=np.float32)
        lo, hi = self._window
        GL.glUseProgram(self._program)
        GL.glUniform1i(self._uniforms["image"], 0)
        GL.glUniform1f(self._uniforms["lo"], lo)
        GL.glUniform1f(self._uniforms["inv_width"], 1.0 / max(hi - lo, 1e-12))
        GL.glUniform1i(self._uniforms["invert"], int(self._invert))
        GL.glUniform1i(self._uniforms["rgb"], int(self._rgb))
        GL.glActiveTexture(GL.GL_TEXTURE0)
        GL.glBindTexture(GL.GL_TEXTURE_2D, self._texture)
        GL.glBindVertexArray(self._vao)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self._vbo)
        GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, quad.nbytes, quad)
        GL.glDrawArrays(GL.GL_TRIANGLE_STRIP, 0, 4)
        GL.glBindVertexArray(0)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
        GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
        GL.glUseProgram(0)

    # -------------------------------------------------------------------------------------- overlay
    def _draw_overlay(
        self,
        painter: QPainter,
        w: float,
        h: float,
        frame: Frame | None,
        rect: QRectF,
        info_text: str,
        placeholder: str,
        gl_error: str,
        mm_px: float | None,
        bg: float,
    ) -> None:
        """The annotations of a canvas of w x h logical pixels showing ``frame`` in ``rect`` (or the placeholder,
        or the OpenGL error); ``bg`` is the clear colour's grey level."""
        if not self._annotator.warm:
            self._annotator.warm_glyphs(painter, bg)
        if gl_error:
            self._annotator.text(
                painter, w / 2, h / 2, gl_error, Qt.AlignmentFlag.AlignCenter, 11, colour=QColor(255, 120, 120)
            )
            return
        if frame is None:
            self._annotator.text(
                painter, w / 2, h / 2, placeholder, Qt.AlignmentFlag.AlignCenter, 13, colour=QColor(200, 200, 200)
            )
            return
        self._annotator.draw(
            painter, w, h, rect, frame.geometry.rotation, self._orientation_known, mm_px, 22 if info_text else 0
        )
        info = info_text
        if frame.quality != "final":
            info = f"{info}   [{frame.quality}]" if info else f"[{frame.quality}]"
        if info:
            A = Qt.AlignmentFlag
            self._annotator.text(painter, 10, 8, info, A.AlignLeft | A.AlignTop, 10, colour=QColor(230, 230, 230))

    # --------------------------------------------------------------------------------------- events
    def event(self, event: QEvent) -> bool:
        et = event.type()
        if et == QEvent.Type.Leave:
            self.cursor_moved.emit(None)
        elif et in (QEvent.Type.DragEnter, QEvent.Type.DragMove):
            if event.mimeData().hasUrls() and any(u.isLocalFile() for u in event.mimeData().urls()):
                event.acceptProposedAction()
            else:
                event.ignore()
            return True
        elif et == QEvent.Type.Drop:
            paths = [u.toLocalFile() for u in event.mimeData().urls() if u.isLocalFile()]
            if paths:
                event.acceptProposedAction()
                self.files_dropped.emit(paths)
            return True
        return super().event(event)
