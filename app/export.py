"""Writing frames to files: PNG as shown, 16-bit TIFF or float32 .npy data, each with a JSON sidecar (no Qt)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from fvr_core import Frame

from .state import DisplaySettings
from .worker import VolumeInfo, window_to_uint8

__all__ = ["EXPORT_FILTERS", "sidecar_path", "export_paths", "export_frame", "sidecar_record"]

#: file-dialog filters and the extension each writes
EXPORT_FILTERS = {
    "PNG image as shown (*.png)": ".png",
    "16-bit TIFF data (*.tif *.tiff)": ".tif",
    "float32 NumPy data (*.npy)": ".npy",
}


def sidecar_path(path: str | Path) -> Path:
    """The JSON sidecar of an export: ``OUT.png`` -> ``OUT.png.json`` (as ``fvr render`` writes it)."""
    p = Path(path)
    return p.with_name(p.name + ".json")


def export_paths(path: str | Path) -> list[Path]:
    """Every file an export to ``path`` writes (the image and its sidecar)."""
    return [Path(path), sidecar_path(path)]


def _write(path: Path, frame: Frame, display: DisplaySettings) -> dict:
    ext = path.suffix.lower()
    image = frame.image
    if ext == ".png":
        from PIL import Image  # noqa: PLC0415

        Image.fromarray(window_to_uint8(image, display.window, display.invert)).save(path)
        return {"encoding": "8-bit windowed, as shown", "window": list(display.window), "inverted": display.invert}
    if ext in (".tif", ".tiff"):
        import tifffile  # noqa: PLC0415

        lo = min(0.0, float(image.min()))
        top = max(float(image.max()) - lo, 1e-30)
        u16 = np.clip((image - lo) / top * 65535.0 + 0.5, 0, 65535).astype(np.uint16)
        px_cm = 10.0 / frame.geometry.pixel_size  # pixels per centimetre
        tifffile.imwrite(path, u16, resolution=(px_cm, px_cm), resolutionunit="CENTIMETER",
                         description=json.dumps({"value_offset": lo, "value_scale": top / 65535.0}))
        return {"encoding": "16-bit, value = offset + pixel * scale", "offset": lo, "scale": top / 65535.0}
    if ext == ".npy":
        np.save(path, image.astype(np.float32))
        return {"encoding": "float32 line integrals (value x mm)"}
    raise ValueError(f"unknown export type {path.suffix!r}: use .png, .tif/.tiff or .npy")


def sidecar_record(frame: Frame, info: VolumeInfo, display: DisplaySettings, estimate: dict | None,
                   encoding: dict) -> dict:
    """The JSON record beside every exported image (same keys as ``fvr render``'s, plus the display)."""
    return {
        "volume": {"name": info.name, "path": info.path, "shape": list(info.shape),
                   "spacing_mm": list(info.spacing), "units": info.units, "modality": info.modality},
        "geometry": frame.geometry.to_dict(),
        "value_floor": info.floor,
        "transfer_function": frame.transfer.to_dict(),
        "basis": info.basis,
        "t": info.n_spectra - 1,
        "complex_spectra": info.n_spectra,
        "quality": frame.quality,
        "error_estimates": {k: (v if isinstance(v, bool) or math.isfinite(v) else None)
                            for k, v in (estimate or {}).items() if isinstance(v, (int, float, bool))},
        "image_values": "line integrals of (value - floor) * w(value) along the view, in value x mm",
        "file_encoding": encoding,
        "display": {"window": list(display.window), "inverted": display.invert},
        "timings_ms": {k: float(v) for k, v in frame.timings.items()},
    }


def export_frame(path: str | Path, frame: Frame, info: VolumeInfo, display: DisplaySettings,
                 estimate: dict | None = None) -> list[Path]:
    """Write ``frame`` to ``path`` (type from the extension) and its sidecar; overwrites (the caller asks)."""
    path = Path(path)
    if not path.parent.is_dir():
        raise ValueError(f"the folder {path.parent} does not exist")
    encoding = _write(path, frame, display)
    side = sidecar_path(path)
    side.write_text(json.dumps(sidecar_record(frame, info, display, estimate, encoding), indent=2))
    return [path, side]
