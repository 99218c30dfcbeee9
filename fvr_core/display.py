"""From line integrals to pixels and files: the display window, the 8- and 16-bit encodings, and publishing an
image with its JSON sidecar without a race. One home for these rules: ``fvr render`` and the viewer both use it.

Images are 2-D float arrays of line integrals (value x mm), rows = image down, columns = image right.

Publishing (:func:`publish`) writes every file under a unique temporary name in its target folder, then moves
them into place. Without ``overwrite`` each target is claimed with a hard link (or an exclusive create where the
file system has no links), which fails if the target appeared meanwhile: two programs writing the same name at
once never replace each other's result, and a refusal leaves nothing behind.
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "IMAGE_SUFFIXES",
    "OutputExistsError",
    "auto_window",
    "window_unit",
    "WATER_HU",
    "to_uint8",
    "to_uint16",
    "sidecar_path",
    "write_image",
    "check_targets",
    "publish",
    "publish_image",
    "publish_colour_image",
    "write_colour_image",
    "json_number",
]

#: the extensions an image file is written with (PNG 8-bit windowed, TIFF 16-bit data, NumPy float32 data)
IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".npy")

#: pixels the auto window looks at (a regular subsample of larger images: the percentile barely moves)
_WINDOW_SAMPLE = 40_000


class OutputExistsError(FileExistsError):
    """An output file exists (or appeared while rendering) and replacing it was not allowed."""


def auto_window(image: np.ndarray) -> tuple[float, float]:
    """The default display window (low, high) of a line-integral image.

    Low is 0: line integrals of a classified volume are never negative, so what lies below 0 is ringing or
    truncation error and must not take the contrast (a threshold keeping a few voxels showed its ringing at full
    contrast, issue 14). High is the 99.8th percentile of the pixels at or above 0 (a few bright pixels do not dim
    the rest; how many pixels ring below 0 does not move it), but at least a quarter of the maximum (a small bright
    object is not washed out by the ringing around it). Never empty: a flat or empty image gets a window of width
    1. Non-finite pixels are ignored.
    """
    sample = np.asarray(image, dtype=np.float32)
    if sample.ndim == 2 and sample.size > _WINDOW_SAMPLE:
        step = int(math.ceil(math.sqrt(sample.size / _WINDOW_SAMPLE)))
        sample = sample[::step, ::step]
    flat = sample.ravel()
    flat = flat[np.isfinite(flat)] if not np.isfinite(flat).all() else flat
    flat = flat[flat >= 0.0]  # negative values are ringing or truncation: not ranked
    if flat.size == 0:
        return 0.0, 1.0
    k = max(0, min(flat.size - 1, int(0.998 * (flat.size - 1))))
    hi = max(float(np.partition(flat, k)[k]), 0.25 * float(flat.max()))
    lo = 0.0
    if not math.isfinite(hi) or hi <= lo:
        hi = lo + 1.0
    return lo, hi


#: the value of water in Hounsfield units: the reference of the water-equivalent window unit
WATER_HU = 0.0


def window_unit(units: str, floor: float, image_max: float) -> tuple[str, float]:
    """The unit a person reads the display window (level, width) in: ``(name, scale)``, shown = integral / scale.

    The one home of this rule (the viewer's level/width boxes and its status bar use it).

    Parameters
    ----------
    units : str
        The volume's value units; ``'HU'`` (any case) is CT in Hounsfield units.
    floor : float
        The floor of the classified volume ``g(v) = (v - floor) w(v)`` (:func:`fvr_core.transfer.default_floor`:
        -1024 HU for CT).
    image_max : float
        The maximum of the image shown (line integrals, value x mm), the reference of the per-cent unit.

    Returns
    -------
    name : {'mm water', '%', 'value·mm'}
    scale : float
        CT in HU: ``WATER_HU - floor`` (1024 at the CT floor of -1024 HU), so a line integral of ``HU - floor``
        over mm divided by it is millimetres of water equivalent: 1 mm of water (0 HU) counts 1 mm, 1 mm of bone
        at +1000 HU about 1.98 mm, 1 mm of air (-1000 HU) 0.023 mm (the floor, not -1000 HU, weighs nothing).
        Otherwise per cent of ``image_max``: ``image_max / 100``. Where neither reference is positive and finite
        (a floor at or above 0 HU, an empty image): the image's own unit, scale 1.
    """
    if units.strip().upper() == "HU":
        scale = WATER_HU - float(floor)
        if math.isfinite(scale) and scale > 0:
            return "mm water", scale
    elif math.isfinite(image_max) and image_max > 0:
        return "%", float(image_max) / 100.0
    return "value·mm", 1.0


def to_uint8(image: np.ndarray, window: tuple[float, float], invert: bool = False) -> np.ndarray:
    """Grey levels 0..255 of ``image`` through the window (low -> 0, high -> 255), as the viewer's shader maps
    them; ``invert`` shows dense material dark, like film."""
    lo, hi = float(window[0]), float(window[1])
    out = np.clip((np.asarray(image, dtype=np.float32) - lo) / max(hi - lo, 1e-30), 0.0, 1.0)
    if invert:
        out = 1.0 - out
    return np.rint(out * 255.0).astype(np.uint8)


def to_uint16(image: np.ndarray) -> tuple[np.ndarray, float, float]:
    """``(pixels, offset, scale)``: 16-bit data with value = offset + pixel * scale over the image's whole range.

    The offset is 0 or the (negative) minimum, so the ringing below zero is kept rather than clipped.
    """
    image = np.asarray(image, dtype=np.float64)
    offset = min(float(image.min()), 0.0) if image.size else 0.0
    scale = max((float(image.max()) if image.size else 0.0) - offset, 1e-30) / 65535.0
    u16 = np.clip((image - offset) / scale + 0.5, 0, 65535).astype(np.uint16)
    return u16, offset, scale


def sidecar_path(path: str | Path) -> Path:
    """The JSON sidecar of an image file: ``OUT.png`` -> ``OUT.png.json``."""
    p = Path(path)
    return p.with_name(p.name + ".json")


def json_number(x: float) -> float | None:
    """A float for JSON, which has no Infinity or NaN: those are written as null."""
    return float(x) if math.isfinite(x) else None


def _check_image(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 2 or image.size == 0:
        raise ValueError(f"an image must be a non-empty 2-D array, got shape {image.shape}")
    if not np.isfinite(image).all():
        bad = int(image.size - np.count_nonzero(np.isfinite(image)))
        raise ValueError(
            f"the image has {bad} non-finite pixel(s) (NaN or Inf) and was not written; this is a "
            "bug (please report it with the command)"
        )
    return image


def write_image(
    path: str | Path,
    image: np.ndarray,
    window: tuple[float, float] | None = None,
    *,
    invert: bool = False,
    pixel_size_mm: float | None = None,
    suffix: str | None = None,
) -> dict:
    """Write ``image`` to ``path`` in the format its extension (or ``suffix``) names; returns the encoding for
    the sidecar.

    ``.png``: 8-bit through ``window`` (default :func:`auto_window`), as shown. ``.tif``/``.tiff``: 16-bit data,
    value = offset + pixel * scale (in the sidecar and the TIFF's one ImageDescription), with the pixel size as
    its resolution. ``.npy``: float32 line integrals. Writes ``path`` directly: use :func:`publish` for outputs.
    """
    path = Path(path)
    image = _check_image(image)
    ext = (path.suffix if suffix is None else suffix).lower()
    if ext == ".npy":
        with open(path, "wb") as f:
            np.save(f, image.astype(np.float32))
        return {"encoding": "float32 line integrals (value x mm)"}
    if ext == ".png":
        from PIL import Image

        lo, hi = auto_window(image) if window is None else (float(window[0]), float(window[1]))
        Image.fromarray(to_uint8(image, (lo, hi), invert)).save(path, format="PNG")
        return {"encoding": "8-bit windowed, as shown", "window": [lo, hi], "inverted": bool(invert)}
    if ext in (".tif", ".tiff"):
        import tifffile

        u16, offset, scale = to_uint16(image)
        extra: dict = {}
        if pixel_size_mm is not None and math.isfinite(pixel_size_mm) and pixel_size_mm > 0:
            px_cm = 10.0 / pixel_size_mm  # pixels per centimetre
            extra = {"resolution": (px_cm, px_cm), "resolutionunit": "CENTIMETER"}
        # metadata=None: the description below is the file's only ImageDescription (tifffile adds its own else)
        tifffile.imwrite(
            path, u16, metadata=None, description=json.dumps({"value_offset": offset, "value_scale": scale}), **extra
        )
        return {"encoding": "16-bit, value = offset + pixel * scale", "offset": offset, "scale": scale}
    raise ValueError(f"unknown image type {ext!r}: use .png, .tif/.tiff or .npy")


def check_targets(paths: Sequence[str | Path], overwrite: bool = False) -> None:
    """Refuse, before any work, outputs that could not be written: raises :class:`OutputExistsError` or
    ValueError with a message naming the file and the fix. The claim itself happens in :func:`publish`."""
    for p in map(Path, paths):
        if p.name in ("", ".", ".."):
            raise ValueError(f"{str(p)!r} is not a file name; give a file name ending in .png, .tif/.tiff or .npy")
        folder = p.parent
        if not folder.is_dir():
            raise ValueError(f"the output folder {folder} does not exist; create it or choose another")
        if p.is_dir():
            raise ValueError(f"{p} is a folder; choose another output file name")
        if p.exists() and not overwrite:
            raise OutputExistsError(f"{p} exists; pass --overwrite (or confirm) to replace it")
        try:
            with tempfile.NamedTemporaryFile(dir=folder, prefix=".fvr-write-test-"):
                pass
        except OSError as exc:
            raise ValueError(
                f"the output folder {folder} is not writable ({exc.strerror or exc}); choose a folder you can write to"
            ) from None
        if p.exists() and not os.access(p, os.W_OK):
            raise ValueError(f"{p} exists and is read-only; choose another name or make it writable")


def _umask() -> int:
    """The process's umask, read without changing it (Linux); 0o022 where it cannot be read."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022


def _temporary(target: Path) -> Path:
    """A new, empty file with a unique name beside ``target``, with the permissions a new file gets there."""
    fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".partial")
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes it 0600; the published file is an ordinary one
    finally:
        os.close(fd)
    return Path(name)


def _claim(tmp: Path, target: Path) -> None:
    """Move ``tmp`` to ``target`` only if ``target`` does not exist (atomically where links work)."""
    try:
        os.link(tmp, target)
    except FileExistsError:
        raise OutputExistsError(
            f"{target} appeared while this one was being written (another program wrote "
            "it); nothing was replaced: pass --overwrite to replace it"
        ) from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK, errno.ENOTSUP):
            raise
        # no hard links here (FAT, some network shares): an exclusive create claims the name instead
        try:
            fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            raise OutputExistsError(
                f"{target} appeared while this one was being written; nothing was replaced: "
                "pass --overwrite to replace it"
            ) from None
        with os.fdopen(fd, "wb") as dst, open(tmp, "rb") as src:
            shutil.copyfileobj(src, dst)
    tmp.unlink(missing_ok=True)


def _space_message(exc: OSError, target: Path) -> OSError:
    if exc.errno == errno.ENOSPC:
        return OSError(
            errno.ENOSPC,
            f"the disk holding {target.parent} is full; nothing was written (free some space or choose another folder)",
        )
    if exc.errno == errno.EDQUOT:
        return OSError(errno.EDQUOT, f"the disk quota for {target.parent} is exceeded; nothing was written")
    return OSError(exc.errno, f"could not write {target}: {exc.strerror or exc}; nothing was written")


def publish(files: Sequence[tuple[str | Path, Callable[[Path], None]]], overwrite: bool = False) -> list[Path]:
    """Write several files all or nothing: ``files`` is a sequence of (target, writer), where ``writer(tmp)``
    writes the content to the temporary path it is given (in the target's folder).

    Without ``overwrite`` an existing target, or one that appears meanwhile, raises :class:`OutputExistsError`
    and nothing is replaced; targets already claimed by this call are removed again. Disk full and other write
    failures raise OSError naming the target (not the temporary file). Returns the targets.
    """
    targets = [Path(t) for t, _ in files]
    temps: list[Path] = []
    claimed: list[Path] = []
    try:
        for target, (_, writer) in zip(targets, files):
            tmp = _temporary(target)
            temps.append(tmp)
            try:
                writer(tmp)
            except OSError as exc:
                raise _space_message(exc, target) from None
        for target, tmp in zip(targets, temps):
            if overwrite:
                os.replace(tmp, target)
            else:
                _claim(tmp, target)
                claimed.append(target)
    except BaseException:
        for target in claimed:  # ours: claimed by this call from its own temporary file
            target.unlink(missing_ok=True)
        raise
    finally:
        for tmp in temps:
            tmp.unlink(missing_ok=True)
    return targets


def publish_image(
    path: str | Path,
    image: np.ndarray,
    record: Callable[[dict], dict],
    *,
    window: tuple[float, float] | None = None,
    invert: bool = False,
    pixel_size_mm: float | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Publish ``image`` at ``path`` and its sidecar ``path.json`` (all or nothing, see :func:`publish`).

    ``record(encoding)`` returns the sidecar's JSON object given the image's encoding (from :func:`write_image`).
    """
    path = Path(path)
    _check_image(image)
    encoding: dict = {}

    def image_writer(tmp: Path) -> None:
        encoding.update(write_image(tmp, image, window, invert=invert, pixel_size_mm=pixel_size_mm, suffix=path.suffix))

    def sidecar_writer(tmp: Path) -> None:
        tmp.write_text(json.dumps(record(dict(encoding)), indent=2, allow_nan=False))

    return publish([(path, image_writer), (sidecar_path(path), sidecar_writer)], overwrite=overwrite)


def write_colour_image(
    path: str | Path,
    rgb: np.ndarray,
    planes: np.ndarray,
    window: tuple[float, float] | None = None,
    *,
    pixel_size_mm: float | None = None,
    suffix: str | None = None,
) -> dict:
    """Write a colour image (``fvr_core.classes``) in the format its extension names; returns the encoding.

    ``.png``: 8-bit RGB, every channel through one ``window`` (default :func:`auto_window` of the brightest
    channel, so the colours keep their ratios). ``.tif``/``.tiff``: 16-bit per channel RGB, value = offset +
    pixel * scale with one offset and scale for the three channels. ``.npy``: the float32 ``planes`` (one per
    class, (n, rows, cols)), the class images before they were coloured.
    """
    path = Path(path)
    rgb = np.asarray(rgb, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.size == 0 or not np.isfinite(rgb).all():
        raise ValueError(f"a colour image must be a finite (rows, cols, 3) array, got shape {rgb.shape}")
    ext = (path.suffix if suffix is None else suffix).lower()
    if ext == ".npy":
        with open(path, "wb") as f:
            np.save(f, np.asarray(planes, dtype=np.float32))
        return {"encoding": "float32 line integrals (value x mm), one plane per class (n, rows, cols)"}
    if ext == ".png":
        from PIL import Image

        lo, hi = auto_window(rgb.max(axis=2)) if window is None else (float(window[0]), float(window[1]))
        Image.fromarray(to_uint8(rgb, (lo, hi)), mode="RGB").save(path, format="PNG")
        return {"encoding": "8-bit RGB, one window for the three channels", "window": [lo, hi]}
    if ext in (".tif", ".tiff"):
        import tifffile

        u16, offset, scale = to_uint16(rgb)
        extra: dict = {}
        if pixel_size_mm is not None and math.isfinite(pixel_size_mm) and pixel_size_mm > 0:
            px_cm = 10.0 / pixel_size_mm
            extra = {"resolution": (px_cm, px_cm), "resolutionunit": "CENTIMETER"}
        tifffile.imwrite(
            path,
            u16,
            photometric="rgb",
            metadata=None,
            description=json.dumps({"value_offset": offset, "value_scale": scale}),
            **extra,
        )
        return {"encoding": "16-bit RGB, value = offset + pixel * scale", "offset": offset, "scale": scale}
    raise ValueError(f"unknown image type {ext!r}: use .png, .tif/.tiff or .npy")


def publish_colour_image(
    path: str | Path,
    rgb: np.ndarray,
    planes: np.ndarray,
    record: Callable[[dict], dict],
    *,
    pixel_size_mm: float | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Publish a colour image and its sidecar, all or nothing (:func:`publish`, :func:`write_colour_image`)."""
    path = Path(path)
    encoding: dict = {}

    def image_writer(tmp: Path) -> None:
        encoding.update(write_colour_image(tmp, rgb, planes, pixel_size_mm=pixel_size_mm, suffix=path.suffix))

    def sidecar_writer(tmp: Path) -> None:
        tmp.write_text(json.dumps(record(dict(encoding)), indent=2, allow_nan=False))

    return publish([(path, image_writer), (sidecar_path(path), sidecar_writer)], overwrite=overwrite)
