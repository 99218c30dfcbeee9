"""fvr_core: Fourier volume rendering with interactive value transfer functions (no GUI dependencies)."""

from .basis import BASES, FourierBasis, SVDBasis, ValueBasis, ValueGrid, make_basis
from ._memory import available_memory
from .estimate import ErrorEstimator
from .renderer import (
    QUALITIES,
    FourierRenderer,
    Frame,
    ImageGeometry,
    NotEnoughMemoryError,
    PreprocessCancelled,
    RenderRequest,
    default_memory_limit,
    memory_estimate,
    render_volume,
)
from .transfer import TransferFunction, default_floor, paper_bound
from .views import NAMED_VIEWS, named_view, view_from_angles
from .volume import Volume

__all__ = [
    "available_memory", "BASES", "FourierBasis", "SVDBasis", "ValueBasis", "ValueGrid", "make_basis", "ErrorEstimator",
    "QUALITIES", "FourierRenderer", "Frame", "ImageGeometry", "NotEnoughMemoryError", "PreprocessCancelled",
    "RenderRequest", "default_memory_limit", "memory_estimate", "render_volume", "TransferFunction", "default_floor", "paper_bound",
    "NAMED_VIEWS", "named_view", "view_from_angles", "Volume",
]
