"""SurfaceWorker: the 3-D pane's background work (threshold surfaces by flying edges on the downsampled volume,
the patient-table rule), in a thread of its own so that neither stalls the GUI."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PySide6.QtCore import QObject, Signal, Slot

from fvr_core import TransferFunction, Volume
from fvr_core.crop import find_table

from .jobs import BACKGROUND_NICE, lower_thread_priority, user_message

__all__ = ["SurfaceRequest", "SurfaceWorker", "surface_levels", "threshold_surface"]


@dataclass(frozen=True, eq=False)
class SurfaceRequest:
    """Surfaces of ``levels`` (values) on ``coarse`` (every step-th voxel), placed by ``affine`` (coarse index ->
    world LPS mm); or, with ``table=True``, the patient-table rule on that copy."""

    id: int
    coarse: np.ndarray
    affine: np.ndarray
    levels: tuple[float, ...] = ()
    table: bool = False
    units: str = ""


def surface_levels(transfer: TransferFunction) -> tuple[float, ...]:
    """The values whose surfaces show ``transfer``: its edge (a window: both), and with a soft edge the band's
    outer end (the edge minus half the width: what the soft edge still keeps a little of)."""
    levels = [transfer.lo] + ([transfer.hi] if transfer.mode == "window" and transfer.hi is not None else [])
    if transfer.soft > 0:
        levels.append(
            transfer.lo - 0.5 * transfer.soft if transfer.mode != "below" else transfer.lo + transfer.soft / 2
        )
    return tuple(float(v) for v in levels)


def threshold_surface(coarse: np.ndarray, affine: np.ndarray, level: float):
    """The surface where ``coarse`` crosses ``level`` (VTK's flying edges) as a pyvista PolyData in world mm
    (LPS); None when the level is outside the values."""
    import pyvista as pv

    lo, hi = float(np.min(coarse)), float(np.max(coarse))
    if not lo < level < hi:
        return None
    grid = pv.ImageData(dimensions=coarse.shape)  # index coordinates: spacing 1, origin 0
    grid.point_data["v"] = np.asarray(coarse, dtype=np.float32).ravel(order="F")  # VTK: i fastest
    mesh = grid.contour([level], scalars="v", method="flying_edges")
    if mesh.n_points == 0:
        return None
    mesh.points = np.asarray(mesh.points, float) @ affine[:3, :3].T + affine[:3, 3]
    return mesh


class SurfaceWorker(QObject):
    """Builds SurfaceRequests in its thread.

    Signals
    -------
    built(int, object)
        Request id and a list of (level, PolyData or None), one per level.
    table_found(int, object)
        Request id and the fvr_core.crop.TableCrop found on the coarse copy (None: no table).
    failed(int, str)
        Request id and a message.
    """

    built = Signal(int, object)
    table_found = Signal(int, object)
    failed = Signal(int, str)

    @Slot(object)
    def build(self, req: SurfaceRequest) -> None:
        lower_thread_priority(BACKGROUND_NICE)
        try:
            if req.table:
                a = req.affine[:3, :3]
                spacing = np.linalg.norm(a, axis=0)
                vol = Volume(req.coarse, spacing=tuple(spacing), origin=tuple(req.affine[:3, 3]), direction=a / spacing)
                self.table_found.emit(req.id, find_table(vol))
                return
            self.built.emit(req.id, [(lv, threshold_surface(req.coarse, req.affine, lv)) for lv in req.levels])
        except Exception as exc:  # no exception leaves a worker slot
            self.failed.emit(req.id, user_message(exc))
