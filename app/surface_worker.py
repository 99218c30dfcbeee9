"""SurfaceWorker: the 3-D pane's background work (threshold surfaces by flying edges on the downsampled volume,
their normals and their decimated level of detail, the patient-table rule), in a thread of its own so that none
of it stalls the GUI."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from PySide6.QtCore import QObject, Signal, Slot

from fvr_core import TransferFunction, Volume
from fvr_core.crop import find_table

from .jobs import BACKGROUND_NICE, lower_thread_priority, user_message

__all__ = [
    "FULL_TRIANGLES",
    "LOD_TRIANGLES",
    "SurfaceRequest",
    "SurfaceWorker",
    "level_of_detail",
    "surface_levels",
    "threshold_surface",
]

#: triangles (about) of the surface the pane draws while its view moves: a frame of the pane in software GL
#: (llvmpipe) costs about 0.5 ms per thousand triangles, and the head CT's skin has 36 000
LOD_TRIANGLES = 6000
#: most triangles (about) of the surface the pane draws at rest; a surface with more is decimated to this many.
#: The head CT's skin has 36 000, but at 0 HU (the soft tissue's noise) its surface has 87 000: that frame took the
#: GUI thread 56-60 ms in software GL (benchmarks/bench_gui.py, the 3-D pane open), over the 50 ms stall target
#: on its own; 40 000 keep a frame near 20-25 ms, so that a busy machine's doubling stays within it
FULL_TRIANGLES = 40_000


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
    (LPS), with point normals (for smooth shading: made here, not by pyvista in the GUI thread at its first
    frame); None when the level is outside the values."""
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
    return _with_normals(mesh)


def level_of_detail(mesh, triangles: int = LOD_TRIANGLES):
    """``mesh`` with about ``triangles`` triangles (VTK's quadric clustering, 15-50 ms for the head's 36 000
    where quadric decimation takes 470 ms), with point normals; ``mesh`` itself when it has no more."""
    import pyvista as pv
    from vtkmodules.vtkFiltersCore import vtkQuadricClustering

    if mesh.n_cells <= triangles:
        return mesh
    extent = np.ptp(np.asarray(mesh.bounds, float).reshape(3, 2), axis=1)
    extent = np.maximum(extent, 1e-6 * extent.max())
    out, n = None, 32.0 * math.sqrt(triangles / LOD_TRIANGLES)  # 32 bins gave the head's skin 6 000
    for _ in range(3):  # a surface's triangles grow with the bins' count squared: a trial, two corrections
        bins = np.maximum(2, np.round(n * extent / extent.max())).astype(int)
        f = vtkQuadricClustering()
        f.SetInputData(mesh)
        f.AutoAdjustNumberOfDivisionsOff()
        f.SetNumberOfDivisions(*(int(b) for b in bins))
        f.Update()
        out = pv.wrap(f.GetOutput())
        if out.n_cells == 0 or abs(out.n_cells - triangles) < 0.2 * triangles:
            break
        n *= float(np.sqrt(triangles / out.n_cells))
    if out is None or out.n_cells == 0 or out.n_cells >= mesh.n_cells:
        return mesh
    return _with_normals(out)


def _with_normals(mesh):
    """``mesh`` with point normals (no split vertices: the surface stays one piece, drawn smooth)."""
    return mesh.compute_normals(cell_normals=False, point_normals=True, split_vertices=False, consistent_normals=False)


class SurfaceWorker(QObject):
    """Builds SurfaceRequests in its thread.

    Signals
    -------
    built(int, object)
        Request id and a list of (level, surface of at most about FULL_TRIANGLES, level of detail), one per level
        (PolyData, or None for both where the level is outside the values).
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
            surfaces = []
            for lv in req.levels:
                mesh = threshold_surface(req.coarse, req.affine, lv)
                if mesh is not None:
                    mesh = level_of_detail(mesh, FULL_TRIANGLES)
                surfaces.append((lv, mesh, None if mesh is None else level_of_detail(mesh)))
            self.built.emit(req.id, surfaces)
        except Exception as exc:  # no exception leaves a worker slot
            self.failed.emit(req.id, user_message(exc))
