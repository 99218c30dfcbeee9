"""ImageCanvas: the rendered frame as a float texture, windowed in a shader, with zoom, pan and annotations.

The frame's float32 line integrals are uploaded unchanged (GL_R32F); window/level and inversion happen in
the fragment shader, so changing the window or showing a frame costs no per-pixel work on the CPU.
Annotations (orientation letters from the frame's rotation, a scale bar in mm, an info line) are drawn with
QPainter over the GL image.

The canvas is a QOpenGLWindow that the main window embeds with ``QWidget.createWindowContainer``, not a
QOpenGLWidget: a QOpenGLWidget makes Qt composite the whole top-level window through OpenGL on every frame
(17-20 ms of GUI-thread time per frame with software OpenGL, measured by benchmarks/bench_gui.py), while a
window of its own repaints only itself. The window never takes keyboard focus, so the main window's shortcuts
and keyboard navigation keep working; files dropped on it are passed on (``files_dropped``).
"""

from __future__ import annotations

import atexit
import ctypes
import math
import weakref

import numpy as np
from OpenGL import GL
from PySide6.QtCore import QEvent, QPointF, QRect, QRectF, Qt, QTimer, Signal
from PySide6.QtGui import QColor, QFont, QGuiApplication, QImage, QMouseEvent, QPainter, QPen, QWheelEvent
from PySide6.QtOpenGL import QOpenGLWindow
from PySide6.QtWidgets import QWidget
from shiboken6 import Shiboken

from fvr_core import Frame

__all__ = ["ImageCanvas", "embed_canvas", "orientation_labels", "nice_scale_length"]

_VERTEX = """
#version 330 core
layout(location = 0) in vec2 pos;
layout(location = 1) in vec2 uv;
out vec2 v_uv;
void main() { v_uv = uv; gl_Position = vec4(pos, 0.0, 1.0); }
"""

_FRAGMENT = """
#version 330 core
in vec2 v_uv;
out vec4 colour;
uniform sampler2D image;
uniform float lo;
uniform float inv_width;
uniform int invert;
void main() {
    float g = clamp((texture(image, v_uv).r - lo) * inv_width, 0.0, 1.0);
    if (invert == 1) g = 1.0 - g;
    colour = vec4(g, g, g, 1.0);
}
"""

_LETTERS = (("L", "R"), ("P", "A"), ("S", "I"))  # world +x, +y, +z (LPS) and their opposites


def orientation_labels(rotation: np.ndarray) -> dict[str, str]:
    """Patient-direction letters at the image's left, right, top and bottom edges for a view rotation.

    Each label lists the world axes a screen direction leans along (components above 0.3), largest first,
    e.g. ``'L'`` for the anterior view's right edge or ``'LA'`` for an oblique view.
    """
    r = np.asarray(rotation, dtype=float)

    def label(d: np.ndarray) -> str:
        order = np.argsort(-np.abs(d))
        return "".join(_LETTERS[a][0 if d[a] > 0 else 1] for a in order if abs(d[a]) > 0.3)

    return {"right": label(r[:, 0]), "left": label(-r[:, 0]), "bottom": label(r[:, 1]), "top": label(-r[:, 1])}


def nice_scale_length(mm_per_pixel: float, target_pixels: float) -> float:
    """A 1-2-5 x 10^n length in mm whose bar is close to ``target_pixels`` long."""
    if not (mm_per_pixel > 0 and target_pixels > 0):
        return 0.0
    raw = mm_per_pixel * target_pixels
    base = 10.0 ** math.floor(math.log10(raw))
    for step in (5.0, 2.0, 1.0):
        if step * base <= raw:
            return step * base
    return base


_containers: weakref.WeakSet[QWidget] = weakref.WeakSet()


def embed_canvas(canvas: ImageCanvas, parent: QWidget) -> QWidget:
    """The widget that shows ``canvas`` inside ``parent`` (it never takes keyboard focus; accepts drops)."""
    container = QWidget.createWindowContainer(canvas, parent)
    container.setMinimumSize(320, 320)
    container.setFocusPolicy(Qt.FocusPolicy.NoFocus)
    container.setAcceptDrops(True)
    _containers.add(container)
    return container


@atexit.register
def _destroy_containers() -> None:
    """At interpreter exit PySide deletes every Python-owned QObject in no particular order; a canvas deleted
    before its container leaves the container a dangling window (a segfault in ~QApplication). Delete the
    containers first: each deletes its canvas. Registered after PySide's own exit hook, so it runs before it."""
    for container in list(_containers):
        if Shiboken.isValid(container):
            Shiboken.delete(container)


class ImageCanvas(QOpenGLWindow):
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
    """

    cursor_moved = Signal(object)
    frame_shown = Signal(object)
    gl_failed = Signal(str)
    files_dropped = Signal(list)
    zoom_finished = Signal()

    FIT_FRACTION = 0.94

    def __init__(self) -> None:
        super().__init__()
        self.setFlag(Qt.WindowType.WindowDoesNotAcceptFocus, True)
        self._frame: Frame | None = None
        self._uploaded: Frame | None = None
        self._announced: Frame | None = None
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
        self._tex_shape: tuple[int, int] | None = None
        self._uniforms: dict[str, int] = {}
        self._zoom_timer = QTimer(self)
        self._zoom_timer.setInterval(16)
        self._zoom_timer.timeout.connect(self._on_zoom_tick)
        self.frames_painted = 0  # distinct frames that reached the screen (benchmarks)
        self.paints = 0  # paintGL calls (tests: a resize repaints)
        self._fonts: dict[tuple[int, bool], QFont] = {}
        self._glyphs_warm = False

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
            self.update()

    def set_placeholder(self, text: str) -> None:
        """Text shown while there is no frame (e.g. loading progress)."""
        if text != self._placeholder:
            self._placeholder = text
            self.update()

    def set_info_text(self, text: str) -> None:
        """One line of information drawn in the top-left corner."""
        if text != self._info_text:
            self._info_text = text
            self.update()

    def set_fit_zoom(self, zoom: float) -> None:
        """The zoom that 'zoom to fit' restores (the main window fits the volume, not the field of view)."""
        self._fit_zoom = float(np.clip(zoom, 0.1, 40.0))

    def set_fit_region(self, centre_mm: tuple[float, float], extent_mm: tuple[float, float],
                       field_of_view: float) -> None:
        """What 'zoom to fit' shows: a region of the image (centre offset right/down and size, in mm)."""
        self._fit_region = (centre_mm, extent_mm, float(field_of_view))

    def zoom_to_fit(self) -> None:
        """Zoom and pan so the fit region (or the whole field of view) fills the widget."""
        self._zoom_timer.stop()
        region = getattr(self, "_fit_region", None)
        side = self.FIT_FRACTION * max(1, min(self.width(), self.height()))
        if region is None:
            self._zoom = self._target_zoom = self._fit_zoom
            self._pan = QPointF(0.0, 0.0)
        else:
            (cu, cv), (eu, ev), fov = region
            w, h = max(1, self.width()), max(1, self.height())
            px_per_mm = min(w / max(eu * 1.06, 1e-6), h / max(ev * 1.06, 1e-6))
            zoom = float(np.clip(px_per_mm * fov / side, 0.1, 40.0))
            self._zoom = self._target_zoom = zoom
            scale = zoom * side / fov  # screen pixels per mm
            self._pan = QPointF(-cu * scale, -cv * scale)
        self.update()

    def zoom_by(self, factor: float, anchor: QPointF | None = None) -> None:
        """Zoom smoothly by ``factor`` keeping the screen point ``anchor`` (default: the centre) fixed."""
        self._target_zoom = float(np.clip(self._target_zoom * factor, 0.1, 40.0))
        self._zoom_anchor = anchor if anchor is not None else QPointF(self.width() / 2, self.height() / 2)
        if not self._zoom_timer.isActive():
            self._zoom_timer.start()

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

    def pixel_at(self, x: float, y: float) -> tuple[float, float] | None:
        """Fractional image pixel (row, col) under a widget position, or None if outside the frame."""
        frame = self._frame
        if frame is None:
            return None
        rect = self.image_rect()
        rows, cols = frame.image.shape
        col = (x - rect.left()) / rect.width() * cols - 0.5
        row = (y - rect.top()) / rect.height() * rows - 0.5
        if -0.5 <= col < cols - 0.5 and -0.5 <= row < rows - 0.5:
            return row, col
        return None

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
    def initializeGL(self) -> None:  # noqa: N802 - Qt override
        try:
            self._init_gl()
            self._gl_ok = True
        except Exception as exc:  # noqa: BLE001 - shown in the widget and reported once
            self._gl_ok = False
            self._gl_error = f"OpenGL 3.3 is needed to show images: {exc}"
            QTimer.singleShot(0, lambda: self.gl_failed.emit(self._gl_error))

    def _init_gl(self) -> None:
        def compile_shader(src: str, kind: int) -> int:
            sh = GL.glCreateShader(kind)
            GL.glShaderSource(sh, src)
            GL.glCompileShader(sh)
            if not GL.glGetShaderiv(sh, GL.GL_COMPILE_STATUS):
                raise RuntimeError(GL.glGetShaderInfoLog(sh).decode(errors="replace"))
            return sh

        vs = compile_shader(_VERTEX, GL.GL_VERTEX_SHADER)
        fs = compile_shader(_FRAGMENT, GL.GL_FRAGMENT_SHADER)
        prog = GL.glCreateProgram()
        GL.glAttachShader(prog, vs)
        GL.glAttachShader(prog, fs)
        GL.glLinkProgram(prog)
        if not GL.glGetProgramiv(prog, GL.GL_LINK_STATUS):
            raise RuntimeError(GL.glGetProgramInfoLog(prog).decode(errors="replace"))
        GL.glDeleteShader(vs)
        GL.glDeleteShader(fs)
        self._program = prog
        self._uniforms = {n: GL.glGetUniformLocation(prog, n) for n in ("image", "lo", "inv_width", "invert")}
        self._vao = GL.glGenVertexArrays(1)
        self._vbo = GL.glGenBuffers(1)
        GL.glBindVertexArray(self._vao)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self._vbo)
        GL.glBufferData(GL.GL_ARRAY_BUFFER, 16 * 4, None, GL.GL_DYNAMIC_DRAW)
        GL.glEnableVertexAttribArray(0)
        GL.glVertexAttribPointer(0, 2, GL.GL_FLOAT, False, 16, ctypes.c_void_p(0))
        GL.glEnableVertexAttribArray(1)
        GL.glVertexAttribPointer(1, 2, GL.GL_FLOAT, False, 16, ctypes.c_void_p(8))
        GL.glBindVertexArray(0)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
        self._texture = GL.glGenTextures(1)
        GL.glBindTexture(GL.GL_TEXTURE_2D, self._texture)
        for param, value in ((GL.GL_TEXTURE_MIN_FILTER, GL.GL_LINEAR), (GL.GL_TEXTURE_MAG_FILTER, GL.GL_LINEAR),
                             (GL.GL_TEXTURE_WRAP_S, GL.GL_CLAMP_TO_EDGE), (GL.GL_TEXTURE_WRAP_T, GL.GL_CLAMP_TO_EDGE)):
            GL.glTexParameteri(GL.GL_TEXTURE_2D, param, value)
        GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
        self._tex_shape = None
        self._uploaded = None
        self._glyphs_warm = False

    def _upload(self, frame: Frame) -> None:
        image = np.ascontiguousarray(frame.image, dtype=np.float32)
        rows, cols = image.shape
        GL.glBindTexture(GL.GL_TEXTURE_2D, self._texture)
        GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 4)  # float rows are 4-byte aligned; QPainter's glyph cache
        # also relies on the default of 4, so never leave another value behind
        if self._tex_shape != (rows, cols):
            GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_R32F, cols, rows, 0, GL.GL_RED, GL.GL_FLOAT, image)
            self._tex_shape = (rows, cols)
        else:
            GL.glTexSubImage2D(GL.GL_TEXTURE_2D, 0, 0, 0, cols, rows, GL.GL_RED, GL.GL_FLOAT, image)
        self._uploaded = frame

    def _background_grey(self) -> float:
        lo, hi = self._window
        g = float(np.clip((0.0 - lo) / max(hi - lo, 1e-12), 0.0, 1.0))
        return 1.0 - g if self._invert else g

    def resizeGL(self, w: int, h: int) -> None:  # noqa: N802 - Qt override
        self.update()  # a window manager sends an expose after a resize; without one (Xvfb, some VNC) none comes

    def paintGL(self) -> None:  # noqa: N802 - Qt override
        self.paints += 1
        frame = self._render()
        if frame is not None and frame is not self._announced:
            self._announced = frame
            self.frames_painted += 1
            self.frame_shown.emit(frame)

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
            self._draw_overlay(painter, frame)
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
        quad = np.array([x0, y0, 0.0, 0.0, x1, y0, 1.0, 0.0, x0, y1, 0.0, 1.0, x1, y1, 1.0, 1.0],
                        dtype=np.float32)
        lo, hi = self._window
        GL.glUseProgram(self._program)
        GL.glUniform1i(self._uniforms["image"], 0)
        GL.glUniform1f(self._uniforms["lo"], lo)
        GL.glUniform1f(self._uniforms["inv_width"], 1.0 / max(hi - lo, 1e-12))
        GL.glUniform1i(self._uniforms["invert"], int(self._invert))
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
    def _text(self, painter: QPainter, x: float, y: float, text: str, align: Qt.AlignmentFlag,
              size: int = 11, bold: bool = False, colour: QColor | None = None,
              shadow: QColor | None = None) -> None:
        """Shadowed text anchored at (x, y) with the given alignment, readable on any grey level."""
        key = (size, bold)
        font = self._fonts.get(key)
        if font is None:
            font = QFont(QGuiApplication.font())
            font.setPointSize(size)
            font.setBold(bold)
            self._fonts[key] = font
        painter.setFont(font)
        fm = painter.fontMetrics()
        tw, th = fm.horizontalAdvance(text), fm.height()
        if align & Qt.AlignmentFlag.AlignHCenter:
            x -= tw / 2
        elif align & Qt.AlignmentFlag.AlignRight:
            x -= tw
        if align & Qt.AlignmentFlag.AlignVCenter:
            y += fm.ascent() - th / 2
        elif align & Qt.AlignmentFlag.AlignTop:
            y += fm.ascent()
        # two plain drawText calls: a path outline costs ~10x more on a software GL stack
        painter.setPen(shadow or QColor(0, 0, 0, 220))
        painter.drawText(QPointF(x + 1.2, y + 1.2), text)
        painter.setPen(colour or QColor(255, 214, 90))
        painter.drawText(QPointF(x, y), text)

    #: every character the overlay draws, per font it uses (letters, digits, the info line's text)
    _GLYPHS = "0123456789 .,-+=<>≥≤·%[]()/:_ abcdefghijklmnopqrstuvwxyz ABCDEFGHIJKLMNOPQRSTUVWXYZ"

    def _warm_glyphs(self, painter: QPainter) -> None:
        """Rasterise every glyph of every overlay font once, invisibly (in the clear colour), before the first
        frame: a glyph first drawn in the middle of a drag (a new orientation letter, '[preview]') grows the
        GL paint engine's glyph cache on the GUI thread, tens of milliseconds with software OpenGL."""
        bg = self._background_grey() if self._frame is not None else 0.08
        colour = QColor.fromRgbF(bg, bg, bg)
        for size, bold in ((16, True), (10, False), (11, False), (13, False)):
            self._text(painter, 4, 4, self._GLYPHS, Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignTop, size,
                       bold, colour=colour, shadow=colour)
        self._glyphs_warm = True

    def _draw_overlay(self, painter: QPainter, frame: Frame | None) -> None:
        if not self._glyphs_warm:
            self._warm_glyphs(painter)
        w, h = self.width(), self.height()
        if not self._gl_ok and self._gl_error:
            self._text(painter, w / 2, h / 2, self._gl_error, Qt.AlignmentFlag.AlignCenter, 11,
                       colour=QColor(255, 120, 120))
            return
        if frame is None:
            self._text(painter, w / 2, h / 2, self._placeholder, Qt.AlignmentFlag.AlignCenter, 13,
                       colour=QColor(200, 200, 200))
            return
        rect = self.image_rect()
        margin = 8.0
        labels = orientation_labels(frame.geometry.rotation)
        cx = float(np.clip(rect.center().x(), 30, w - 30))
        cy = float(np.clip(rect.center().y(), 30, h - 30))
        A = Qt.AlignmentFlag
        self._text(painter, max(margin, rect.left() + margin), cy, labels["left"], A.AlignLeft | A.AlignVCenter,
                   16, True)
        self._text(painter, min(w - margin, rect.right() - margin), cy, labels["right"],
                   A.AlignRight | A.AlignVCenter, 16, True)
        top = max(margin + (22 if self._info_text else 0), rect.top() + margin)  # below the info line
        self._text(painter, cx, top, labels["top"], A.AlignHCenter | A.AlignTop, 16, True)
        self._text(painter, cx, min(h - margin, rect.bottom() - margin), labels["bottom"],
                   A.AlignHCenter | A.AlignBottom, 16, True)
        # scale bar, bottom left
        mm_px = self.mm_per_screen_pixel()
        if mm_px:
            length_mm = nice_scale_length(mm_px, 0.2 * w)
            bar = length_mm / mm_px
            x0, y0 = 16.0, h - 18.0
            painter.setPen(QPen(QColor(0, 0, 0, 200), 5.0))
            painter.drawLine(QPointF(x0, y0), QPointF(x0 + bar, y0))
            painter.setPen(QPen(QColor(255, 214, 90), 2.0))
            painter.drawLine(QPointF(x0, y0), QPointF(x0 + bar, y0))
            painter.drawLine(QPointF(x0, y0 - 5), QPointF(x0, y0 + 5))
            painter.drawLine(QPointF(x0 + bar, y0 - 5), QPointF(x0 + bar, y0 + 5))
            self._text(painter, x0 + bar / 2, y0 - 8, f"{length_mm:g} mm", A.AlignHCenter | A.AlignBottom, 10)
        info = self._info_text
        if frame.quality != "final":
            info = f"{info}   [{frame.quality}]" if info else f"[{frame.quality}]"
        if info:
            self._text(painter, 10, 8, info, A.AlignLeft | A.AlignTop, 10, colour=QColor(230, 230, 230))

    # --------------------------------------------------------------------------------------- events
    def wheelEvent(self, event: QWheelEvent) -> None:  # noqa: N802 - Qt override
        delta = event.angleDelta().y() or event.pixelDelta().y()
        if delta:
            self.zoom_by(2.0 ** (delta / 600.0), event.position())
        event.accept()

    def _on_zoom_tick(self) -> None:
        anchor = self._zoom_anchor
        step = math.log(self._target_zoom / self._zoom)
        if abs(step) < 1e-3:
            factor = self._target_zoom / self._zoom
            self._zoom_timer.stop()
            QTimer.singleShot(0, self.zoom_finished.emit)  # after this tick has applied the zoom
        else:
            factor = math.exp(0.4 * step)
        cx = self.width() / 2.0 + self._pan.x()
        cy = self.height() / 2.0 + self._pan.y()
        new_cx = anchor.x() - (anchor.x() - cx) * factor
        new_cy = anchor.y() - (anchor.y() - cy) * factor
        self._zoom *= factor
        self._pan = QPointF(new_cx - self.width() / 2.0, new_cy - self.height() / 2.0)
        self.update()

    def mousePressEvent(self, event: QMouseEvent) -> None:  # noqa: N802 - Qt override
        if event.button() == Qt.MouseButton.MiddleButton:
            self._pan_start = event.position() - self._pan
            self.setCursor(Qt.CursorShape.ClosedHandCursor)
            event.accept()
            return
        super().mousePressEvent(event)

    def mouseMoveEvent(self, event: QMouseEvent) -> None:  # noqa: N802 - Qt override
        pos = event.position()
        if self._pan_start is not None:
            self._pan = pos - self._pan_start
            self.update()
        if event.buttons() == Qt.MouseButton.NoButton:
            self._report_cursor(pos)  # not while dragging: a status-bar repaint per move costs a window flush
        super().mouseMoveEvent(event)

    def mouseReleaseEvent(self, event: QMouseEvent) -> None:  # noqa: N802 - Qt override
        if event.button() == Qt.MouseButton.MiddleButton and self._pan_start is not None:
            self._pan_start = None
            self.unsetCursor()
            event.accept()
            return
        super().mouseReleaseEvent(event)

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

    def _report_cursor(self, pos: QPointF) -> None:
        rc = self.pixel_at(pos.x(), pos.y())
        frame = self._frame
        if rc is None or frame is None:
            self.cursor_moved.emit(None)
            return
        row, col = rc
        r, c = int(round(row)), int(round(col))
        r = min(max(r, 0), frame.image.shape[0] - 1)
        c = min(max(c, 0), frame.image.shape[1] - 1)
        self.cursor_moved.emit({"row": r, "col": c, "value": float(frame.image[r, c]),
                                "world": frame.geometry.world_of_pixel(row, col)})
