"""PrepareWorker: loads volumes and builds their FourierRenderers in its own thread."""

from __future__ import annotations

import os
import threading
import time
import warnings
from collections.abc import Callable

import numpy as np
from PySide6.QtCore import QObject, Signal, Slot

from fvr_core import (
    FourierRenderer,
    PreprocessCancelled,
    Volume,
    default_memory_limit,
    memory_estimate,
)
from fvr_core.cache import default_cache
from fvr_core.crop import CropBox, box_from_mm, box_to_mm, coarse_step, crop_record, crop_volume
from fvr_core.io import load_volume
from fvr_core.volume import orientation_known

from .jobs import (
    PREPARE_NICE,
    PrepareJob,
    VolumeInfo,
    lower_thread_priority,
    user_message,
)
from .loading import content_corners, volume_kind

__all__ = ["PrepareWorker"]


class PrepareWorker(QObject):
    """Loads volumes and builds FourierRenderers in its own thread.

    Signals
    -------
    progress(int, float, str)
        Job id, fraction 0..1 (loading is 0..0.1), message.
    prepared(int, object, object)
        Job id, the new FourierRenderer, its VolumeInfo (goes to RenderWorker.install).
    failed(int, str)
        Job id and a user-readable message.
    cancelled(int)
        Job id; the user cancelled.
    series_choice_needed(int, object)
        Job id and the loader's exception: a DICOM folder holds several series; ask which.
    raw_params_needed(int, object)
        Job id and the loader's RawParamsRequiredError: a headerless file; ask for its layout.
    too_large(int, object)
        The volume or its spectra would not fit in memory (job id, the exception): offer to downsample.
    release_requested(object)
        A threading.Event: the current renderer must be dropped to fit the new spectra (RenderWorker.release).
    """

    progress = Signal(int, float, str)
    prepared = Signal(int, object, object)
    failed = Signal(int, str)
    cancelled = Signal(int)
    series_choice_needed = Signal(int, object)
    raw_params_needed = Signal(int, object)
    too_large = Signal(int, object)
    release_requested = Signal(object)

    def __init__(self) -> None:
        super().__init__()
        self.has_renderer = False  # written by the GUI thread; a hint for the memory check

    @Slot(object)
    def prepare(self, job: PrepareJob) -> None:
        """Load ``job.source`` and build its spectra; emit prepared, failed or cancelled."""
        lower_thread_priority(PREPARE_NICE)
        last = [0.0]

        def report(fraction: float, message: str) -> None:
            now = time.perf_counter()
            if now - last[0] >= 0.05 or fraction >= 1.0:
                last[0] = now
                self.progress.emit(job.job_id, float(fraction), message)

        try:
            t0 = time.perf_counter()
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                volume = self._load(job, report)
                full_box = box_to_mm(volume, CropBox.full(volume.shape))
                dropped = ""
                if job.crop_mm is not None:
                    volume, dropped = _apply_crop(volume, job)
            notes = [str(w.message) for w in caught] + ([dropped] if dropped else [])
            meta_notes = volume.meta.get("warnings", []) if isinstance(volume.meta, dict) else []
            notes += [str(n) for n in (meta_notes if isinstance(meta_notes, (list, tuple)) else [meta_notes])]
            load_s = time.perf_counter() - t0
            if job.cancel.is_set():
                raise PreprocessCancelled("cancelled")
            self._make_room(job, volume)
            renderer = FourierRenderer(
                volume,
                basis=job.basis,
                n_spectra=job.n_spectra,
                image_size=job.image_size,
                progress=lambda f, m: report(0.1 + 0.9 * f, m),
                cancel=job.cancel.is_set,
                exact_edges=job.exact_edges,
                cache=default_cache(),
            )
            step = coarse_step(volume.shape)
            coarse = np.ascontiguousarray(volume.data[::step, ::step, ::step])
            info = VolumeInfo(
                name=volume.name or (os.path.basename(job.path) if job.path else "volume"),
                path=job.path,
                kind=volume_kind(volume),
                shape=volume.shape,
                spacing=volume.spacing,
                units=volume.units,
                modality=volume.modality,
                value_range=renderer.value_range,
                floor=renderer.floor,
                values=np.array(renderer.grid.values),
                hist=np.array(renderer.hist),
                basis=job.basis,
                basis_description=renderer.basis.describe(),
                n_spectra=renderer.basis.n_spectra,
                image_size=renderer.image_size,
                field_of_view=renderer.field_of_view,
                nbytes=renderer.nbytes,
                load_seconds=load_s,
                preprocess_seconds=renderer.preprocess_seconds,
                job_id=job.job_id,
                warnings=tuple(dict.fromkeys(notes)),
                content=content_corners(volume, renderer.floor),
                center=np.array(volume.center),
                dicom=dict(volume.meta["dicom_identity"]) if volume.meta.get("dicom_identity") else None,
                orientation_known=orientation_known(volume),
                crop=crop_record(volume),
                crop_dropped=bool(dropped),
                affine=volume.affine,
                full_box_mm=full_box,
                coarse=coarse,
                coarse_step=step,
            )
        except PreprocessCancelled:
            self.cancelled.emit(job.job_id)
            return
        except Exception as exc:
            if job.cancel.is_set():
                self.cancelled.emit(job.job_id)
            elif type(exc).__name__ == "MultipleSeriesError":
                self.series_choice_needed.emit(job.job_id, exc)
            elif type(exc).__name__ == "RawParamsRequiredError":
                self.raw_params_needed.emit(job.job_id, exc)
            elif type(exc).__name__ in ("VolumeTooLargeError", "NotEnoughMemoryError") and job.path:
                self.too_large.emit(job.job_id, exc)
            else:
                self.failed.emit(job.job_id, user_message(exc))
            return
        del volume
        self.prepared.emit(job.job_id, renderer, info)

    def _load(self, job: PrepareJob, report: Callable[[float, str], None]) -> Volume:
        src = job.source
        if isinstance(src, Volume):
            return src
        if callable(src):
            report(0.0, f"making {job.label or 'the volume'}")
            return src()
        report(0.0, f"reading {os.path.basename(str(src).rstrip(os.sep))}")
        return load_volume(
            str(src),
            raw=job.raw,
            series_uid=job.series_uid,
            progress=lambda f, m: report(0.1 * f, m),
            cancel=job.cancel.is_set,
            downsample=job.downsample,
            spacing=job.spacing,
        )

    def _make_room(self, job: PrepareJob, volume: Volume) -> None:
        """If the new spectra do not fit next to the current ones, ask the render worker to drop them."""
        if not self.has_renderer:
            return
        need = memory_estimate(volume.shape, job.n_spectra, exact_edges=job.basis == "svd")
        if need <= default_memory_limit():
            return
        done = threading.Event()
        self.release_requested.emit(done)
        while not done.wait(0.05):
            if job.cancel.is_set():
                raise PreprocessCancelled("cancelled")
        self.has_renderer = False


def _apply_crop(volume: Volume, job: PrepareJob) -> tuple[Volume, str]:
    """The voxels of ``job.crop_mm`` of ``volume``, and ``""``; a remembered crop (``job.crop_check``) that no
    longer fits the file gives the whole volume and the note why (a crop asked for now that does not fit raises)."""
    try:
        cropped = crop_volume(volume, box_from_mm(volume, job.crop_mm))
    except ValueError as exc:
        if job.crop_check is None:
            raise
        return volume, _dropped_note(volume, str(exc))
    if job.crop_check is not None:
        why = _crop_changed(crop_record(cropped), job.crop_check)
        if why:
            return volume, _dropped_note(volume, why)
    return cropped, ""


def _dropped_note(volume: Volume, why: str) -> str:
    name = volume.name or "this file"
    return (
        f"The crop remembered for {name} no longer fits the file ({why}): it was dropped and the whole volume "
        "opened; crop it again in the 3-D navigator (View > 3-D navigator)."
    )


def _crop_changed(now: dict | None, then: dict) -> str:
    """Why the crop record ``now`` (the remembered box applied to the file as it is) is not ``then`` (what it
    gave when remembered), or ``""`` when it is the same crop."""
    try:
        if now is None:
            return "it keeps nothing of the file"
        if list(now["file_shape"]) != [int(n) for n in then["file_shape"]]:
            a, b = ("×".join(str(int(n)) for n in r["file_shape"]) for r in (now, then))
            return f"the file now has {a} voxels, the crop was made on {b}"
        if list(now["step"]) != [int(n) for n in then["step"]]:
            return "the file is now read with another downsample step"
        if now["index_ranges"] != [[int(a), int(b)] for a, b in then["index_ranges"]]:
            return "its box now holds other voxels of the file (the file's position or voxel size changed)"
        if not np.allclose(now["bounds_mm_lps"], np.asarray(then["bounds_mm_lps"], float), rtol=0, atol=1e-3):
            return "the file's voxels now lie at other positions (its origin or voxel size changed)"
    except (KeyError, TypeError, ValueError) as exc:
        return f"the remembered crop is unreadable: {exc}"
    return ""
