"""Writing frames to files: PNG as shown, 16-bit TIFF or float32 .npy data, or a DICOM Secondary Capture, each
with a JSON sidecar (no Qt)."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from fvr_core import Frame, ImageGeometry
from fvr_core.dicom_out import DICOM_SUFFIXES, publish_dicom, series_description
from fvr_core.display import IMAGE_SUFFIXES, publish, publish_image, sidecar_path, to_uint8
from fvr_core.effects import Effects

from .jobs import VolumeInfo
from .model import DisplaySettings

__all__ = [
    "EXPORT_FILTERS",
    "EXPORT_SUFFIXES",
    "sidecar_path",
    "export_paths",
    "export_frame",
    "burn_in",
    "sidecar_record",
    "dicom_description",
    "ExportRegion",
    "visible_region",
    "MAX_EXPORT_SIDE",
    "settle_extension",
    "target_problem",
    "effects_at",
]


def effects_at(effects: Effects, shown_pixel: float, pixel: float) -> Effects:
    """``effects`` on pixels of ``pixel`` mm, shown on pixels of ``shown_pixel`` mm: the shading's relief stays
    the one shown in mm (so an export looks as the screen does), its pixel sizes scaled to the new pixels (at
    most 50 of them, the most Effects takes)."""
    if effects.relief_px <= 0:
        return effects
    return replace(effects, relief_px=min(50.0, effects.relief_px * shown_pixel / pixel))


#: most pixels per side of an exported image (finer pixels are made coarser to fit, and the user is told)
MAX_EXPORT_SIDE = 4096


@dataclass(frozen=True)
class ExportRegion:
    """The part of the image plane visible on the canvas, and the pixels it is exported at.

    ``offset_mm``: the region's centre from the shown frame's centre, along the image's right and down (mm);
    ``extent_mm``: its width and height (mm); ``shape``: (rows, cols) of ``pixel_size`` mm pixels, so that the
    exported image covers the extent to within a pixel; ``capped``: the pixels were made coarser than ``wanted``
    (the data's or the screen's) to stay within MAX_EXPORT_SIDE pixels per side.
    """

    offset_mm: tuple[float, float]
    extent_mm: tuple[float, float]
    pixel_size: float
    shape: tuple[int, int]
    wanted: float
    capped: bool

    def geometry(self, shown: ImageGeometry) -> ImageGeometry:
        """The export's geometry: ``shown``'s rotation, centred on the region, this shape and pixel size."""
        centre = shown.centre + self.offset_mm[0] * shown.right + self.offset_mm[1] * shown.down
        return ImageGeometry(shown.rotation, centre, self.pixel_size, self.shape)

    def to_dict(self, shown: ImageGeometry) -> dict:
        return {
            "centre_offset_mm": list(self.offset_mm),
            "extent_mm": list(self.extent_mm),
            "centre_world_mm": self.geometry(shown).centre.tolist(),
            "rotation": shown.rotation.tolist(),
            "pixel_size_mm": self.pixel_size,
            "shape_rows_cols": list(self.shape),
            "wanted_pixel_size_mm": self.wanted,
            "capped_to_max_side": self.capped,
        }


def _even_count(length: float, pixel: float) -> int:
    """Pixels of ``pixel`` mm covering ``length`` mm to within a pixel, even (a centred crop of the renderer's
    working image is then exact), at least 2."""
    return max(2, 2 * int(round(length / pixel / 2.0)))


def visible_region(
    canvas_size: tuple[float, float],
    image_rect: tuple[float, float, float],
    shown: ImageGeometry,
    data_mm: float,
    device_pixel_ratio: float = 1.0,
    at_least_screen: bool = True,
    max_side: int = MAX_EXPORT_SIDE,
) -> ExportRegion | None:
    """The region of ``shown`` (the frame on the canvas) that a canvas of ``canvas_size`` (w, h logical pixels)
    shows, with the image square at ``image_rect`` (left, top, side), or None if none of it is on screen.

    Pixel size: ``data_mm`` (the finest voxel spacing) or the screen's device pixels there if finer (never
    fewer pixels than the screen shows; ``data_mm`` alone without ``at_least_screen``), made coarser when a side
    would exceed ``max_side`` pixels."""
    w, h = canvas_size
    left, top, side = image_rect
    x0, x1 = max(0.0, left), min(float(w), left + side)
    y0, y1 = max(0.0, top), min(float(h), top + side)
    if x1 <= x0 or y1 <= y0 or side <= 0:
        return None
    mm_px = shown.pixel_size * shown.shape[1] / side  # mm per logical pixel
    offset = (((x0 + x1) / 2.0 - (left + side / 2.0)) * mm_px, ((y0 + y1) / 2.0 - (top + side / 2.0)) * mm_px)
    extent = ((x1 - x0) * mm_px, (y1 - y0) * mm_px)
    wanted = float(data_mm)
    if at_least_screen:
        wanted = min(wanted, mm_px / max(device_pixel_ratio, 1e-9))
    pixel = wanted
    longest = max(extent)
    capped = longest / pixel > max_side
    if capped:
        pixel = longest / max_side
    shape = (min(max_side, _even_count(extent[1], pixel)), min(max_side, _even_count(extent[0], pixel)))
    return ExportRegion(tuple(map(float, offset)), tuple(map(float, extent)), float(pixel), shape, wanted, capped)


#: file-dialog filters and the extension each writes
EXPORT_FILTERS = {
    "PNG image as shown (*.png)": ".png",
    "16-bit TIFF data (*.tif *.tiff)": ".tif",
    "float32 NumPy data (*.npy)": ".npy",
    "DICOM Secondary Capture, 16-bit (*.dcm)": ".dcm",
}
#: the extensions an image export writes
EXPORT_SUFFIXES = IMAGE_SUFFIXES + DICOM_SUFFIXES

#: extensions of other image, document and data formats: a typed name ending in one of these is refused with a
#: message (it is not silently given a second extension, as in ``a.jpg.png``); any other ending (``scan_v1.5``)
#: is part of the name and gets the chosen type's extension appended
FOREIGN_SUFFIXES = frozenset(
    (
        ".jpg",
        ".jpeg",
        ".jpe",
        ".jfif",
        ".jp2",
        ".j2k",
        ".bmp",
        ".dib",
        ".gif",
        ".png",
        ".apng",
        ".tif",
        ".tiff",
        ".webp",
        ".tga",
        ".ppm",
        ".pgm",
        ".pbm",
        ".pnm",
        ".exr",
        ".hdr",
        ".ico",
        ".heic",
        ".heif",
        ".avif",
        ".svg",
        ".pdf",
        ".eps",
        ".ps",
        ".mp4",
        ".avi",
        ".mov",
        ".mkv",
        ".webm",
        ".npy",
        ".npz",
        ".mat",
        ".csv",
        ".txt",
        ".json",
        ".raw",
        ".nrrd",
        ".nhdr",
        ".nii",
        ".gz",
        ".mha",
        ".mhd",
        ".dcm",
    )
)


def settle_extension(path: str, allowed: Sequence[str], default: str) -> str:
    """The file a save dialog's answer ``path`` is written to: ``path`` itself when it ends in one of the
    ``allowed`` extensions (any case), else ``path + default`` (the chosen filter's extension).

    Raises ValueError (a message for the user) when ``path`` ends in the extension of another format, e.g.
    ``a.jpg`` where only PNG, TIFF and .npy are written.
    """
    suffix = Path(path).suffix.lower()
    if suffix in {a.lower() for a in allowed}:
        return path
    if suffix in FOREIGN_SUFFIXES:
        offered = allowed[0] if len(allowed) == 1 else f"{', '.join(allowed[:-1])} or {allowed[-1]}"
        raise ValueError(
            f"{Path(path).name}: {suffix} files are not written here (nothing was saved); give a "
            f"name ending in {offered}, or no extension to get the type chosen in the dialog"
        )
    return path + default


def target_problem(path: str | Path) -> str | None:
    """Why ``path`` cannot be written (a lower-case message naming the folder and the fix), or None.

    Tries to create (and removes) a temporary file in the folder: permission bits alone do not tell (root may
    write almost anywhere by the bits, yet not into /proc or a read-only mount).
    """
    p = Path(path)
    folder = p.parent
    if not folder.is_dir():
        return f"the folder {folder} does not exist; choose an existing folder (or create it first)"
    if p.is_dir():
        return f"{p} is a folder; choose a file name"
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".fvr-write-test-"):
            pass
    except OSError as exc:
        return (
            f"the folder {folder} is not writable (creating a file there failed: {exc.strerror or exc}); "
            "choose a folder you can write to"
        )
    if p.exists() and not os.access(p, os.W_OK):
        return f"{p} exists and is read-only; choose another name or make it writable"
    return None


def export_paths(path: str | Path) -> list[Path]:
    """Every file an export to ``path`` writes (the image and its sidecar)."""
    return [Path(path), sidecar_path(path)]


def sidecar_record(
    frame: Frame,
    info: VolumeInfo,
    display: DisplaySettings,
    estimate: dict | None,
    encoding: dict,
    region: dict | None = None,
) -> dict:
    """The JSON record beside every exported image (same keys as ``fvr render``'s, plus the display, and with
    ``region``, what part of the canvas's view it is and whether it is exact)."""
    record = {
        "volume": info.record(),
        "geometry": frame.geometry.to_dict(),
        "value_floor": info.floor,
        "transfer_function": frame.transfer.to_dict(),
        "basis": info.basis,
        "t": info.n_spectra - 1,
        "complex_spectra": info.n_spectra,
        "quality": frame.quality,
        "antialias": frame.antialiased,
        "error_estimates": {
            k: (v if isinstance(v, bool) or math.isfinite(v) else None)
            for k, v in (estimate or {}).items()
            if isinstance(v, (int, float, bool))
        },
        "image_values": "line integrals of (value - floor) * w(value) along the view, in value x mm",
        "file_encoding": encoding,
        "display": {"window": list(display.window), "inverted": display.invert},
        "timings_ms": {k: float(v) for k, v in frame.timings.items() if isinstance(v, (int, float))},
    }
    if region is not None:
        record["region"] = region
    return record


def dicom_description(frame: Frame, info: VolumeInfo) -> str:
    """The DICOM export's SeriesDescription: the transfer function (with units) and the view."""
    units = f" {info.units}" if info.units else ""
    return series_description(frame.transfer.describe() + units, frame.geometry.rotation)


def burn_in(grey: np.ndarray, layer: np.ndarray) -> np.ndarray:
    """(rows, cols, 3) uint8: the (rows, cols) uint8 grey image with the RGBA ``layer`` (straight alpha) laid over
    it; pixels the layer leaves transparent keep their grey level exactly."""
    if layer.shape[:2] != grey.shape or layer.shape[2] != 4:
        raise ValueError(f"the annotation layer is {layer.shape}, the image {grey.shape}: they must match")
    alpha = layer[..., 3:4].astype(np.float32) / 255.0
    out = grey[..., None].astype(np.float32) * (1.0 - alpha) + layer[..., :3].astype(np.float32) * alpha
    return np.rint(out).astype(np.uint8)


def _publish_annotated(path: Path, frame: Frame, display: DisplaySettings, layer: np.ndarray, record) -> list[Path]:
    from PIL import Image

    rgb = burn_in(to_uint8(frame.image, display.window, display.invert), layer)
    encoding = {
        "encoding": "8-bit RGB windowed as shown, with burned-in annotations (grey where there are none)",
        "window": list(display.window),
        "inverted": bool(display.invert),
    }
    text = json.dumps(record(encoding), indent=2, allow_nan=False)
    return publish(
        [
            (path, lambda tmp: Image.fromarray(rgb, "RGB").save(tmp, format="PNG")),
            (sidecar_path(path), lambda tmp: tmp.write_text(text)),
        ],
        overwrite=True,
    )


def export_frame(
    path: str | Path,
    frame: Frame,
    info: VolumeInfo,
    display: DisplaySettings,
    estimate: dict | None = None,
    patient_name: str = "",
    region: dict | None = None,
    annotations: tuple[np.ndarray, dict] | None = None,
) -> list[Path]:
    """Write ``frame`` to ``path`` (type from the extension) and its sidecar, all or nothing
    (:func:`fvr_core.display.publish_image`); replaces them (the caller asks first).

    ``.dcm``: a Secondary Capture in the source's study (``info.dicom``); from a non-DICOM source one of the
    patient ``patient_name``, or anonymous when it is empty. ``annotations`` (PNG only): an RGBA layer of the
    image's size and its record (app.burn_in.annotation_overlay), burned into the pixels and named in the
    sidecar's ``annotations``."""
    path = Path(path)
    if not path.parent.is_dir():
        raise ValueError(f"the folder {path.parent} does not exist")
    if path.suffix.lower() not in EXPORT_SUFFIXES:
        raise ValueError(f"unknown export type {path.suffix!r}: use .png, .tif/.tiff, .npy or .dcm")
    if path.suffix.lower() in DICOM_SUFFIXES:
        identity = info.dicom or ({"PatientName": patient_name} if patient_name.strip() else None)
        return publish_dicom(
            path,
            frame.image,
            lambda enc: sidecar_record(frame, info, display, estimate, enc, region),
            overwrite=True,
            rotation=frame.geometry.rotation,
            pixel_size_mm=frame.geometry.pixel_size,
            window=display.window,
            invert=display.invert,
            identity=identity,
            units=info.units,
            description=dicom_description(frame, info),
        )
    if annotations is not None:
        if path.suffix.lower() != ".png":
            raise ValueError(f"annotations are burned into PNG images only, not {path.suffix}; save a .png")
        layer, burned = annotations

        def annotated_record(enc: dict) -> dict:
            return dict(sidecar_record(frame, info, display, estimate, enc, region), annotations=burned)

        return _publish_annotated(path, frame, display, layer, annotated_record)
    return publish_image(
        path,
        frame.image,
        lambda enc: sidecar_record(frame, info, display, estimate, enc, region),
        window=display.window,
        invert=display.invert,
        pixel_size_mm=frame.geometry.pixel_size,
        overwrite=True,
    )
