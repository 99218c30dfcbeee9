"""Baseline renderers the FVR engine is compared against in ``bench_engine.py``.

Both compute (or, for VTK, approximate) the same image as ``FourierRenderer.render``: the line integral,
in value x mm, of the classified volume ``(value - floor) * w(value)`` along parallel rays.

* :class:`SpatialRenderer` -- scipy.ndimage resampling of the volume on the FVR image's own pixel grid
  (``Frame.geometry``), trilinear (order=1), rays along ``geometry.view_direction`` with a step of the
  smallest voxel spacing, summed along the ray. The work is split into row chunks over a thread pool
  (scipy.ndimage and numpy release the GIL). A new view = resample + classify + sum; a transfer-function
  change = classify + sum of the samples kept from the last view (its fair best case).
* :class:`VTKRayCaster` -- VTK's CPU ray caster (vtkFixedPointVolumeRayCastMapper) in additive blend mode
  through pyvista, offscreen, parallel projection with the FVR field of view. A new view = camera change +
  render + screenshot; a threshold change = new opacity step at tau + render. Its screenshot
  correlates with the FVR image (checked in the benchmark), so the camera and field of view match.

Only ``numpy`` / ``scipy`` are imported at module level; pyvista/VTK only when a VTKRayCaster is made.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy import ndimage

__all__ = ["SpatialRenderer", "VTKRayCaster", "relative_l2"]


def relative_l2(image: np.ndarray, reference: np.ndarray) -> float:
    """||image - reference|| / ||reference|| (float64)."""
    a = np.asarray(image, dtype=np.float64)
    b = np.asarray(reference, dtype=np.float64)
    den = np.linalg.norm(b)
    return float(np.linalg.norm(a - b) / den) if den > 0 else float(np.linalg.norm(a))


def _chunks(n: int, parts: int) -> list[tuple[int, int]]:
    edges = np.linspace(0, n, max(1, min(n, parts)) + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


class SpatialRenderer:
    """Spatial-domain threshold projection by trilinear resampling along the view (scipy.ndimage).

    Parameters
    ----------
    volume : fvr_core.Volume
    floor : float
        The FVR renderer's floor (``renderer.floor``): classified value is ``(v - floor) * w(v)``.
    step : float, optional
        Sample spacing along the ray in mm; default the smallest voxel spacing.
    workers : int, optional
        Threads; default all cores.
    """

    def __init__(self, volume, floor: float, step: float | None = None, workers: int | None = None) -> None:
        self.volume = volume
        self.floor = float(floor)
        self.step = float(min(volume.spacing) if step is None else step)
        self.workers = int(workers or os.cpu_count() or 1)
        # C order is the faster layout for ndimage's inner loop (the volume itself may be F-ordered)
        self.data = np.ascontiguousarray(volume.data)
        self._inv = np.linalg.inv(volume.index_to_world)
        self._pool = ThreadPoolExecutor(self.workers)
        self.samples: np.ndarray | None = None  # (rows, cols, n_steps) float32 of the last view
        self.geometry = None

    def close(self) -> None:
        self._pool.shutdown(wait=True)
        self.samples = None

    def __enter__(self) -> SpatialRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def n_steps(self, geometry) -> int:
        """Samples per ray: the ray spans the whole field of view (the volume diagonal) centred on the plane."""
        rows, cols = geometry.shape
        length = max(rows, cols) * geometry.pixel_size  # = field of view at the default pixel size
        return int(np.ceil(length / self.step)) + 1

    def _resample(self, data: np.ndarray, geometry, cval: float) -> np.ndarray:
        rows, cols = geometry.shape
        ns = self.n_steps(geometry)
        s0 = (ns - 1) / 2.0
        inv = self._inv
        # index coordinates = offset + M @ (row, col, s)
        m = np.column_stack(
            [
                inv @ (geometry.pixel_size * geometry.down),
                inv @ (geometry.pixel_size * geometry.right),
                inv @ (self.step * geometry.view_direction),
            ]
        )
        start = geometry.pixel00 - s0 * self.step * geometry.view_direction - np.asarray(self.volume.origin)
        offset = inv @ start
        out = np.empty((rows, cols, ns), dtype=np.float32)

        def work(r0: int, r1: int) -> None:
            ndimage.affine_transform(
                data,
                m,
                offset + r0 * m[:, 0],
                output_shape=(r1 - r0, cols, ns),
                output=out[r0:r1],
                order=1,
                mode="constant",
                cval=cval,
                prefilter=False,
            )

        list(self._pool.map(lambda rr: work(*rr), _chunks(rows, 4 * self.workers)))
        return out

    def resample(self, geometry) -> np.ndarray:
        """Values at (row, col, s): pixel (row, col) at ``geometry.world_of_pixel``, s along the view direction.

        Outside the volume the value is the floor (classified to 0). The samples are kept for
        :meth:`classify_sum` (a transfer-function change of this view).
        """
        out = self._resample(self.data, geometry, self.floor)
        self.samples, self.geometry = out, geometry
        return out

    def render_preclassified(self, geometry, transfer) -> np.ndarray:
        """Classify the voxels first, then resample and sum: the order FVR uses (for the agreement check only).

        Post-classification (:meth:`render`) applies w to interpolated values, which moves a hard threshold
        edge by up to a voxel; pre-classification is what the FVR spectra represent. Not timed.
        """
        v = self.data.astype(np.float32)
        g = np.maximum(v - np.float32(self.floor), 0) * transfer.weight(v).astype(np.float32)
        s = self._resample(g, geometry, 0.0)
        return s.sum(axis=-1, dtype=np.float32) * self.step

    def classify_sum(self, transfer, samples: np.ndarray | None = None) -> np.ndarray:
        """Line integral of (v - floor) * w(v) over the samples (mm units), float32 (rows, cols)."""
        s = self.samples if samples is None else samples
        if s is None:
            raise RuntimeError("no view resampled yet: call resample() or render() first")
        out = np.empty(s.shape[:2], dtype=np.float32)
        floor, step = np.float32(self.floor), self.step
        hard_above = transfer.mode == "above" and transfer.soft == 0
        tau = np.float32(transfer.lo)

        def work(r0: int, r1: int) -> None:
            blk = s[r0:r1]
            if hard_above:  # the fast path: one comparison, one subtraction
                g = np.where(blk >= tau, blk - floor, np.float32(0))
            else:
                g = (blk - floor) * transfer.weight(blk).astype(np.float32)
                np.maximum(g, 0, out=g)
            out[r0:r1] = g.sum(axis=-1, dtype=np.float32) * step

        list(self._pool.map(lambda rr: work(*rr), _chunks(s.shape[0], 4 * self.workers)))
        return out

    def render(self, geometry, transfer) -> np.ndarray:
        """A new view: resample + classify + sum."""
        self.resample(geometry)
        return self.classify_sum(transfer)


class VTKRayCaster:
    """vtkFixedPointVolumeRayCastMapper in additive blend mode via pyvista, offscreen.

    The camera is orthographic with the FVR field of view, one ray per pixel, sample distance = the
    smallest voxel spacing (no automatic sample-distance adjustment), so the work per frame matches the
    FVR final image. The volume is placed in VTK with its spacing only (axis-aligned); rotations are given
    in the volume's world frame and mapped into that index-aligned frame.
    """

    def __init__(
        self,
        volume,
        image_size: int,
        field_of_view: float,
        floor: float,
        sample_distance: float | None = None,
        opacity_level: float | None = None,
    ) -> None:
        import pyvista as pv

        pv.OFF_SCREEN = True
        self.volume = volume
        self.fov = float(field_of_view)
        self.floor = float(floor)
        data = np.asarray(volume.data)
        if data.dtype.kind == "f" or data.dtype.itemsize > 2:
            data = data.astype(np.float32)
        grid = pv.ImageData(dimensions=data.shape, spacing=volume.spacing, origin=(0.0, 0.0, 0.0))
        grid.point_data["v"] = data.ravel(order="F")  # VTK: x (i) fastest
        self.vmin, self.vmax = float(data.min()), float(data.max())
        self.plotter = pv.Plotter(off_screen=True, window_size=(int(image_size), int(image_size)))
        self.plotter.background_color = "black"
        self.actor = self.plotter.add_volume(
            grid,
            scalars="v",
            mapper="fixed_point",
            blending="additive",
            cmap="gray",
            opacity=[0.0, 1.0],
            clim=(self.vmin, self.vmax),
            show_scalar_bar=False,
            opacity_unit_distance=1.0,
        )
        mapper = self.actor.GetMapper()
        mapper.SetAutoAdjustSampleDistances(False)
        mapper.SetLockSampleDistanceToInputSpacing(False)
        self.sample_distance = float(min(volume.spacing) if sample_distance is None else sample_distance)
        mapper.SetSampleDistance(self.sample_distance)
        mapper.SetImageSampleDistance(1.0)
        self.mapper = mapper
        self.window_class = self.plotter.ren_win.GetClassName()
        self.threads = mapper.GetNumberOfThreads()
        self._opacity = self.actor.GetProperty().GetScalarOpacity()
        self._centre = (np.asarray(data.shape, dtype=float) - 1) / 2.0 * np.asarray(volume.spacing)
        self._dir = np.asarray(volume.direction)
        self.plotter.camera_set = True
        # additive blending sums colour x opacity per sample: a small step height keeps the 8-bit screenshot
        # an unsaturated X-ray-like projection (the cost per frame does not depend on it)
        self.opacity_level = (
            min(1.0, 8.0 * self.sample_distance / self.fov) if opacity_level is None else float(opacity_level)
        )

    def set_view(self, rotation: np.ndarray) -> None:
        """Orthographic camera looking along rotation[:, 2] with image down = rotation[:, 1]."""
        r = self._dir.T @ np.asarray(rotation, dtype=float)  # world -> index-aligned VTK frame
        view, down = r[:, 2], r[:, 1]
        cam = self.plotter.renderer.GetActiveCamera()
        cam.ParallelProjectionOn()
        cam.SetParallelScale(self.fov / 2.0)
        cam.SetFocalPoint(*self._centre)
        cam.SetPosition(*(self._centre - self.fov * view))
        cam.SetViewUp(*(-down))
        cam.SetClippingRange(0.01 * self.fov, 2.0 * self.fov)

    def set_threshold(self, tau: float) -> None:
        """Opacity step at tau: 0 below, ``opacity_level`` at and above (VTK needs a tiny ramp)."""
        eps = 1e-3 * max(self.vmax - self.vmin, 1.0)
        lo, hi = min(self.vmin, tau) - 1.0, max(self.vmax, tau) + 1.0
        otf = self._opacity
        otf.RemoveAllPoints()
        otf.AddPoint(lo, 0.0)
        otf.AddPoint(tau - eps, 0.0)
        otf.AddPoint(tau, self.opacity_level)
        otf.AddPoint(hi, self.opacity_level)

    def render(self) -> None:
        self.plotter.render()

    def screenshot(self) -> np.ndarray:
        return self.plotter.screenshot(return_img=True)

    def new_view(self, rotation: np.ndarray) -> np.ndarray:
        """Camera change + render + screenshot (what a new view costs)."""
        self.set_view(rotation)
        self.render()
        return self.screenshot()

    def threshold_change(self, tau: float) -> None:
        """Opacity transfer function change + render."""
        self.set_threshold(tau)
        self.render()

    def close(self) -> None:
        self.plotter.close()
