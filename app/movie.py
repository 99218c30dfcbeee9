"""Writing a turntable: an animated GIF or an MP4 video (imageio-ffmpeg), grey or RGB, and its JSON sidecar, all
or nothing (no Qt)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fvr_core.display import publish, sidecar_path

from .jobs import VolumeInfo

__all__ = ["MOVIE_SUFFIXES", "write_movie", "turntable_record"]

#: the turntable's file types
MOVIE_SUFFIXES = (".gif", ".mp4")


def _gif_writer(frames: np.ndarray, fps: float):
    def write(tmp: Path) -> None:
        import imageio.v3 as iio

        # encoded in memory, written with a plain file: imageio writing to the path itself leaves a plugin whose
        # __del__ retries the open after a failure ('Exception ignored in: PluginV3.__del__' on stderr)
        data = iio.imwrite("<bytes>", frames, extension=".gif", duration=int(round(1000.0 / fps)), loop=0)
        tmp.write_bytes(data)

    return write


def _mp4_writer(frames: np.ndarray, fps: float):
    def write(tmp: Path) -> None:
        try:
            import imageio_ffmpeg
        except ImportError:
            raise ValueError(
                "MP4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg); save a GIF instead"
            ) from None
        rows, cols = frames.shape[1:3]
        # H.264 in yuv420p wants even sides (the export region's are even); the temporary name has no .mp4
        writer = imageio_ffmpeg.write_frames(
            str(tmp),
            (cols, rows),
            pix_fmt_in="gray" if frames.ndim == 3 else "rgb24",
            fps=fps,
            macro_block_size=2,
            ffmpeg_log_level="error",
            output_params=["-f", "mp4"],
        )
        writer.send(None)
        for frame in frames:
            writer.send(np.ascontiguousarray(frame).tobytes())
        writer.close()

    return write


def write_movie(path: str | Path, frames: np.ndarray, fps: float, record: dict) -> list[Path]:
    """Write ``frames`` ((n, rows, cols) uint8 grey levels, or (n, rows, cols, 3) uint8 RGB) to ``path`` (.gif or
    .mp4 by its extension) at ``fps`` frames per second, and ``record`` as its sidecar ``path.json``; replaces them
    (the caller asked). A GIF holds 256 colours a frame: RGB frames are quantised to a palette of their own."""
    path = Path(path)
    frames = np.asarray(frames)
    rgb = frames.ndim == 4 and frames.shape[3] == 3
    if not (frames.ndim == 3 or rgb) or frames.dtype != np.uint8 or frames.shape[0] == 0:
        raise ValueError(
            f"a turntable needs (n, rows, cols) or (n, rows, cols, 3) uint8 frames, got {frames.shape} {frames.dtype}"
        )
    suffix = path.suffix.lower()
    if suffix not in MOVIE_SUFFIXES:
        raise ValueError(f"unknown turntable type {path.suffix!r}: use .gif or .mp4")
    writer = _gif_writer(frames, fps) if suffix == ".gif" else _mp4_writer(frames, fps)
    full = dict(record, file_encoding={"format": suffix[1:], "frames": int(frames.shape[0]), "fps": float(fps)})
    text = json.dumps(full, indent=2, allow_nan=False)
    return publish([(path, writer), (sidecar_path(path), lambda tmp: tmp.write_text(text))], overwrite=True)


def turntable_record(
    info: VolumeInfo,
    transfer: dict,
    region: dict,
    n_frames: int,
    fps: float,
    axis: np.ndarray,
    invert: bool,
    effects: dict | None = None,
) -> dict:
    """The turntable's sidecar (the grey window is added when the first frame fixes it, ``exact`` for effects
    when the last frame is rendered): what was turned, about which world axis, in what steps, and the framing
    (``region``: as the image export's). ``effects``: ``Effects.to_dict(pixel size)`` of the frames' colour
    classes, depth cue and shading, as the colour image's sidecar has them (its ``classes`` replace the grey
    transfer function)."""
    classes = bool(effects and effects.get("classes"))
    if classes:
        values = (
            "RGB = sum over the classes of weight x colour x the line integrals of (value - floor) * w_class(value), "
            "value x mm, every channel through one window"
        )
    elif effects:
        values = "line integrals of (value - floor) * w(value), value x mm, with the depth cue and shading"
    else:
        values = "line integrals of (value - floor) * w(value) along the view, in value x mm"
    out = {
        "kind": "turntable",
        "volume": info.record(),
        "value_floor": info.floor,
        "transfer_function": None if classes else transfer,
        "image_values": values,
        "region": region,
        "turn": {
            "axis_world": [float(v) for v in axis],
            "about": "the volume centre",
            "frames": int(n_frames),
            "degrees_per_frame": 360.0 / n_frames,
            "fps": float(fps),
        },
        "display": {"inverted": bool(invert)},
    }
    if effects:
        out.update(effects)
    return out
