"""A rendered frame as a DICOM Secondary Capture image (highdicom), for the hospital's PACS (no Qt).

The image is 16-bit grey (the whole range of the line integrals, value = RescaleIntercept + pixel x
RescaleSlope), with the display window as WindowCenter/WindowWidth in those rescaled units, PixelSpacing the
frame's pixel size in mm and PatientOrientation the patient directions of the image's rows and columns.

From a DICOM source the patient and study identity (:data:`fvr_core.io` keeps it in ``meta["dicom_identity"]``)
go into a new series of that study, with new series and instance UIDs and a SeriesDescription naming the
transfer function and the view; without one the export is anonymous unless a patient name is given. Files are
published all or nothing with their JSON sidecar (:func:`fvr_core.display.publish`).
"""

from __future__ import annotations

import datetime
import json
import math
import uuid
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .display import _check_image, auto_window, publish, sidecar_path
from .io._dicom import IDENTITY_KEYWORDS

__all__ = [
    "DICOM_SUFFIXES",
    "SOP_CLASS",
    "anonymous_identity",
    "frame_dataset",
    "orientation_letters",
    "publish_dicom",
    "series_description",
    "view_name",
    "write_dicom",
]

#: the extensions a DICOM export is written with
DICOM_SUFFIXES = (".dcm",)

#: Secondary Capture Image Storage
SOP_CLASS = "1.2.840.10008.5.1.4.1.1.7"

#: identity keywords that pass from the source into the derived series: those the loader keeps
#: (``fvr_core.io``'s IDENTITY_KEYWORDS) but the source series' own
_COPIED = tuple(
    k for k in IDENTITY_KEYWORDS if not k.startswith("Series") and k not in ("Modality", "FrameOfReferenceUID")
)


def anonymous_identity(patient_name: str = "") -> dict:
    """The identity of an export from a non-DICOM source: a new study of an anonymous patient (or of the
    patient named), with a new patient ID so that a PACS keeps it apart from every other patient."""
    name = patient_name.strip() or "ANONYMOUS"
    return {"PatientName": name, "PatientID": f"FVR-{uuid.uuid4().hex[:10].upper()}"}


def orientation_letters(direction: np.ndarray) -> str:
    """The patient-direction letters (LPS: L, P, H for +x, +y, +z) of a direction, major axis first
    (at most two letters, components under a third of the largest left out), as in PatientOrientation."""
    d = np.asarray(direction, dtype=float)
    pos, neg = ("L", "P", "H"), ("R", "A", "F")
    order = np.argsort(-np.abs(d))
    big = float(np.abs(d).max()) or 1.0
    out = "".join((pos if d[i] > 0 else neg)[i] for i in order[:2] if abs(d[i]) >= big / 3.0)
    return out or "L"


def view_name(rotation: np.ndarray) -> str:
    """The named view ``rotation`` shows (anterior, left, ...), or 'oblique'."""
    from .views import NAMED_VIEWS

    r = np.asarray(rotation, dtype=float)
    for name, view in NAMED_VIEWS.items():
        if np.allclose(r, view, atol=1e-6):
            return name
    return "oblique"


def series_description(transfer_text: str, rotation: np.ndarray) -> str:
    """The derived series' description (at most 64 characters, DICOM LO): method, transfer function, view."""
    text = f"FVR {transfer_text}, {view_name(rotation)} view"
    return text if len(text) <= 64 else text[:63] + "…"


def _ds_number(x: float) -> str:
    """``x`` as a DICOM decimal string (16 characters at most)."""
    from pydicom.valuerep import format_number_as_ds

    return format_number_as_ds(float(x) + 0.0) if math.isfinite(x) else "0"


def _encode(image: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(uint16 pixels, intercept, slope) with value = intercept + pixel * slope over the image's whole range,
    computed with the slope and intercept as the file stores them (decimal strings)."""
    image = np.asarray(image, dtype=np.float64)
    intercept = float(_ds_number(min(float(image.min()), 0.0)))
    slope = float(_ds_number(max(float(image.max()) - intercept, 1e-20) / 65535.0))
    if intercept + 65535 * slope < float(image.max()):  # the rounded slope must still reach the maximum
        slope = float(_ds_number(slope * (1 + 1e-9) + 1e-20))
    pixels = np.clip(np.rint((image - intercept) / slope), 0, 65535).astype(np.uint16)
    return pixels, intercept, slope


def frame_dataset(
    image: np.ndarray,
    *,
    rotation: np.ndarray,
    pixel_size_mm: float,
    window: tuple[float, float] | None = None,
    invert: bool = False,
    identity: dict | None = None,
    description: str = "",
    units: str = "",
    series_number: int | None = None,
    derivation: str = "",
):
    """The highdicom SCImage of a frame's line-integral ``image`` (rows down, columns right).

    ``identity``: the source's patient/study keywords (``meta["dicom_identity"]``); without a PatientID (a
    non-DICOM source, perhaps with just a PatientName) a new patient ID and study (:func:`anonymous_identity`).
    ``window`` (default :func:`fvr_core.display.auto_window`) is in image units; ``invert`` writes MONOCHROME1
    (dense material dark). New series and instance UIDs every call.
    """
    import highdicom as hd

    image = _check_image(image)
    source = dict(identity or {})
    if not source.get("PatientID"):  # a non-DICOM source (perhaps with a name typed by the user)
        source.update(anonymous_identity(source.get("PatientName", "")))
    pixels, intercept, slope = _encode(image)
    lo, hi = auto_window(image) if window is None else (float(window[0]), float(window[1]))
    r = np.asarray(rotation, dtype=float)
    now = datetime.datetime.now()
    study_uid = source.get("StudyInstanceUID") or hd.UID()
    if series_number is None:
        try:
            series_number = 1000 + int(source.get("SeriesNumber", 0)) % 1000
        except ValueError:
            series_number = 1000
    with warnings.catch_warnings():  # a one-part name ("Eve") is copied as the source has it
        warnings.filterwarnings("ignore", message=".*unlikely to represent the intended person name")
        ds = hd.sc.SCImage(
            pixel_array=pixels,
            photometric_interpretation="MONOCHROME1" if invert else "MONOCHROME2",
            bits_allocated=16,
            coordinate_system="PATIENT",
            study_instance_uid=study_uid,
            series_instance_uid=hd.UID(),
            series_number=series_number,
            sop_instance_uid=hd.UID(),
            instance_number=1,
            manufacturer="FVR viewer",
            patient_id=source.get("PatientID", ""),
            patient_name=source.get("PatientName", ""),
            patient_birth_date=source.get("PatientBirthDate"),
            patient_sex=source.get("PatientSex") if source.get("PatientSex") in ("M", "F", "O") else None,
            accession_number=source.get("AccessionNumber"),
            study_id=source.get("StudyID"),
            study_date=source.get("StudyDate") or now.strftime("%Y%m%d"),
            study_time=source.get("StudyTime") or now.strftime("%H%M%S"),
            referring_physician_name=source.get("ReferringPhysicianName"),
            pixel_spacing=(float(pixel_size_mm), float(pixel_size_mm)),
            patient_orientation=(orientation_letters(r[:, 0]), orientation_letters(r[:, 1])),
            series_description=description or series_description("rendering", r),
        )
    for key in ("StudyDescription", "InstitutionName", "BodyPartExamined", "PatientAge"):
        if source.get(key):
            setattr(ds, key, source[key])
    for key in ("SeriesDate", "ContentDate"):
        setattr(ds, key, now.strftime("%Y%m%d"))
    for key in ("SeriesTime", "ContentTime"):
        setattr(ds, key, now.strftime("%H%M%S"))
    ds.BurnedInAnnotation = "NO"
    ds.RescaleIntercept = _ds_number(intercept)
    ds.RescaleSlope = _ds_number(slope)
    ds.RescaleType = (f"{units}*mm" if units else "US")[:16]
    ds.WindowCenter = _ds_number(0.5 * (lo + hi))
    ds.WindowWidth = _ds_number(max(hi - lo, slope))
    ds.VOILUTFunction = "LINEAR"
    ds.DerivationDescription = (
        derivation or "Fourier volume rendering: line integrals of the classified volume along the view"
    )[:1024]
    if source.get("SeriesInstanceUID"):  # the series it was rendered from
        from pydicom.dataset import Dataset

        ref = Dataset()
        ref.SeriesInstanceUID = source["SeriesInstanceUID"]
        ref.ReferencedInstanceSequence = []
        ds.ReferencedSeriesSequence = [ref]
    return ds


def write_dicom(path: str | Path, image: np.ndarray, **kwargs) -> dict:
    """Write :func:`frame_dataset` to ``path`` directly; returns the encoding for the sidecar."""
    ds = frame_dataset(image, **kwargs)
    ds.save_as(str(path), enforce_file_format=True)
    return {
        "encoding": "DICOM Secondary Capture, 16-bit, value = RescaleIntercept + pixel * RescaleSlope",
        "rescale_intercept": float(ds.RescaleIntercept),
        "rescale_slope": float(ds.RescaleSlope),
        "window_center": float(ds.WindowCenter),
        "window_width": float(ds.WindowWidth),
        "photometric": str(ds.PhotometricInterpretation),
        "sop_class_uid": SOP_CLASS,
        "study_instance_uid": str(ds.StudyInstanceUID),
        "series_instance_uid": str(ds.SeriesInstanceUID),
        "sop_instance_uid": str(ds.SOPInstanceUID),
        "series_description": str(ds.SeriesDescription),
        "anonymous": not kwargs.get("identity"),
    }


def publish_dicom(
    path: str | Path, image: np.ndarray, record: Callable[[dict], dict], *, overwrite: bool = False, **kwargs
) -> list[Path]:
    """Publish the DICOM file at ``path`` and its sidecar ``path.json``, all or nothing (see
    :func:`fvr_core.display.publish`); ``kwargs`` as :func:`frame_dataset`'s."""
    path = Path(path)
    _check_image(image)
    encoding: dict = {}

    def image_writer(tmp: Path) -> None:
        encoding.update(write_dicom(tmp, image, **kwargs))

    def sidecar_writer(tmp: Path) -> None:
        tmp.write_text(json.dumps(record(dict(encoding)), indent=2, allow_nan=False))

    return publish([(path, image_writer), (sidecar_path(path), sidecar_writer)], overwrite=overwrite)
