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

import ctypes

import numpy as np
from OpenGL import GL
from PySide6.QtCore import QPointF, QRect, QRectF, Qt, QTimer, Signal
from PySide6.QtGui import QImage, QPainter
from PySide6.QtOpenGL import QOpenGLWindow

from fvr_core import Frame

from .canvas_input import CanvasInput, embed_canvas
from .overlay import Overlay

__all__ = ["ImageCanvas", "embed_canvas"]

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
    invert_changed(bool)
        The image is shown inverted (True) or not, from now on.
    """

    cursor_moved = Signal(object)
    frame_shown = Signal(object)
    gl_failed = Signal(str)
    files_dropped = Signal(list)
    zoom_finished = Signal()
    invert_changed = Signal(bool)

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
        self._overlay = Overlay()
        self._zoom_timer = QTimer(self)
        self._zoom_timer.setInterval(16)
        self._zoom_timer.timeout.connect(self._on_zoom_tick)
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
        self._overlay.glyphs_warm = False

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
            self._overlay.draw(painter, self.width(), self.height(), frame, self.image_rect(), self._info_text,
                               self._placeholder, "" if self._gl_ok else self._gl_error,
                               self.mm_per_screen_pixel(), bg)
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

