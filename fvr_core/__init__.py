"""fvr_core: Fourier volume rendering with interactive value transfer functions (no GUI dependencies)."""

import os as _os

# pyFFTW ships its own OpenMP runtime and numba uses the system's: two thread teams in one process. With
# OpenMP's default active wait, each team's threads spin after their work and take the cores from the other,
# so a numba parallel region waits for a preempted thread (measured on 2 cores, per process at random:
# slice kernel 46-74 ms, a 8k-voxel band splat 0.05 or 7.9 ms). Passive waiting ends it (50-51 ms, 0.08 ms).
# Read by each runtime when it loads, so set before pyfftw and numba's thread pool start; a value the user
# set is kept.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from ._memory import available_memory
from .antialias import antialias
from .basis import BASES, FourierBasis, SVDBasis, ValueBasis, ValueGrid, make_basis
from .estimate import ErrorEstimator
from .renderer import (
    QUALITIES,
    FourierRenderer,
    Frame,
    ImageGeometry,
    NotEnoughMemoryError,
    PreprocessCancelled,
    RenderRequest,
    View,
    default_memory_limit,
    memory_estimate,
    render_volume,
)
from .transfer import TransferFunction, default_floor, default_threshold, kept_fraction, paper_bound
from .views import NAMED_VIEWS, named_view, view_from_angles
from .volume import Volume

__all__ = [
    "available_memory",
    "BASES",
    "FourierBasis",
    "SVDBasis",
    "ValueBasis",
    "ValueGrid",
    "make_basis",
    "ErrorEstimator",
    "QUALITIES",
    "FourierRenderer",
    "Frame",
    "ImageGeometry",
    "NotEnoughMemoryError",
    "PreprocessCancelled",
    "RenderRequest",
    "View",
    "default_memory_limit",
    "memory_estimate",
    "render_volume",
    "TransferFunction",
    "default_floor",
    "paper_bound",
    "kept_fraction",
    "default_threshold",
    "antialias",
    "NAMED_VIEWS",
    "named_view",
    "view_from_angles",
    "Volume",
]
