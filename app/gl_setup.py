"""The canvas's OpenGL set-up, done once per context: the windowing shader (grey, or RGB colour classes with one
window for the three channels), the quad's buffers, the texture."""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

from OpenGL import GL

__all__ = ["GLObjects", "make_gl_objects"]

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
uniform int rgb;
void main() {
    vec4 t = texture(image, v_uv);
    vec3 v = rgb == 1 ? t.rgb : vec3(t.r);
    vec3 g = clamp((v - lo) * inv_width, 0.0, 1.0);
    if (invert == 1) g = 1.0 - g;
    colour = vec4(g, 1.0);
}
"""


@dataclass
class GLObjects:
    """The handles the canvas draws with."""

    program: int
    uniforms: dict[str, int]
    vao: int
    vbo: int
    texture: int


def make_gl_objects() -> GLObjects:
    """Compile and link the program, make the quad's vertex array and buffer and the image texture (the
    context is current; raises RuntimeError with the driver's log when a shader does not compile or link)."""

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
    uniforms = {n: GL.glGetUniformLocation(prog, n) for n in ("image", "lo", "inv_width", "invert", "rgb")}
    vao = GL.glGenVertexArrays(1)
    vbo = GL.glGenBuffers(1)
    GL.glBindVertexArray(vao)
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, vbo)
    GL.glBufferData(GL.GL_ARRAY_BUFFER, 16 * 4, None, GL.GL_DYNAMIC_DRAW)
    GL.glEnableVertexAttribArray(0)
    GL.glVertexAttribPointer(0, 2, GL.GL_FLOAT, False, 16, ctypes.c_void_p(0))
    GL.glEnableVertexAttribArray(1)
    GL.glVertexAttribPointer(1, 2, GL.GL_FLOAT, False, 16, ctypes.c_void_p(8))
    GL.glBindVertexArray(0)
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
    texture = GL.glGenTextures(1)
    GL.glBindTexture(GL.GL_TEXTURE_2D, texture)
    for param, value in (
        (GL.GL_TEXTURE_MIN_FILTER, GL.GL_LINEAR),
        (GL.GL_TEXTURE_MAG_FILTER, GL.GL_LINEAR),
        (GL.GL_TEXTURE_WRAP_S, GL.GL_CLAMP_TO_EDGE),
        (GL.GL_TEXTURE_WRAP_T, GL.GL_CLAMP_TO_EDGE),
    ):
        GL.glTexParameteri(GL.GL_TEXTURE_2D, param, value)
    GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
    return GLObjects(prog, uniforms, vao, vbo, texture)
