"""The 3-D pane's surfaces: a surface with many triangles is drawn from a decimated copy (a frame of the pane in
software GL costs about 0.5 ms per thousand triangles, in the GUI thread), and its level of detail is smaller
still. Real VTK filters on a volume whose surface has far more triangles than the budget."""

from __future__ import annotations

import numpy as np

from app.surface_worker import FULL_TRIANGLES, LOD_TRIANGLES, SurfaceRequest, SurfaceWorker


def _rough_volume(n: int = 96, seed: int = 3) -> np.ndarray:
    """Noise smoothed over a few voxels: its surface at the median winds through the whole cube (about 10^5
    triangles), as a CT's surface at 0 HU winds through the soft tissue's noise."""
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((n, n, n)).astype(np.float32)
    for axis in range(3):  # a box filter of 4 voxels along each axis, three times: nearly Gaussian
        for _ in range(3):
            a = (a + np.roll(a, 1, axis) + np.roll(a, 2, axis) + np.roll(a, 3, axis)) / 4.0
    return a


def test_a_surface_over_the_budget_is_drawn_decimated_and_keeps_its_extent() -> None:
    from app.surface_worker import threshold_surface

    coarse = _rough_volume()
    affine = np.diag([2.0, 2.0, 3.0, 1.0])
    level = float(np.median(coarse))
    raw = threshold_surface(coarse, affine, level)
    assert raw.n_cells > 2 * FULL_TRIANGLES  # the case this is about
    built: list = []
    worker = SurfaceWorker()
    worker.built.connect(lambda req_id, surfaces: built.append((req_id, surfaces)))
    worker.failed.connect(lambda req_id, msg: built.append((req_id, msg)))
    worker.build(SurfaceRequest(7, coarse, affine, (level,)))
    assert len(built) == 1 and built[0][0] == 7, built
    ((lv, full, lod),) = built[0][1]
    assert lv == level
    assert 0.5 * FULL_TRIANGLES < full.n_cells <= 1.2 * FULL_TRIANGLES, full.n_cells
    assert 0.5 * LOD_TRIANGLES < lod.n_cells <= 1.25 * LOD_TRIANGLES, lod.n_cells
    # the same surface, coarser: the same box (to a clustering bin), point normals for smooth shading
    extent = np.ptp(np.asarray(raw.bounds).reshape(3, 2), axis=1)
    np.testing.assert_allclose(np.asarray(full.bounds), np.asarray(raw.bounds), atol=0.03 * extent.max())
    assert "Normals" in full.point_data and "Normals" in lod.point_data
    # a surface within the budget is drawn as it is
    small = threshold_surface(coarse[:40, :40, :40], affine, level)
    assert small.n_cells < FULL_TRIANGLES
    built.clear()
    worker.build(SurfaceRequest(8, coarse[:40, :40, :40], affine, (level,)))
    assert built[0][1][0][1].n_cells == small.n_cells
