"""Default display settings per modality."""

from __future__ import annotations

import numpy as np

from ..transfer import CT_FLOOR_HU, default_floor
from ..volume import Volume

#: Upper end of the usual 12-bit CT range in HU.
HU_CEILING = 3071.0


def default_display(volume: Volume) -> dict:
    """Default value floor and window for a volume.

    CT in Hounsfield units: the renderer's floor (:func:`fvr_core.transfer.default_floor`: -1024, air, or the
    data minimum where it is lower) and ``window = (floor, min(max, 3071))``. Anything else: ``floor`` = the
    data minimum and ``window = (min, max)``.

    Parameters
    ----------
    volume : Volume

    Returns
    -------
    dict
        ``{"floor": float, "window": (lo, hi)}`` with ``lo < hi``.
    """
    if not isinstance(volume, Volume):
        raise TypeError(f"`volume` must be a Volume, got {type(volume).__name__}")
    vr = volume.meta.get("value_range") if isinstance(volume.meta, dict) else None
    lo, hi = (float(vr[0]), float(vr[1])) if vr else volume.value_range()
    if volume.units.upper() == "HU" and volume.modality.upper() in ("CT", ""):
        top = min(hi, HU_CEILING)
        floor = default_floor("HU", lo)  # one CT floor rule: the renderer's
        if top > CT_FLOOR_HU:
            return {"floor": floor, "window": (floor, top)}
    if not hi > lo:
        hi = lo + 1.0
    return {"floor": lo, "window": (lo, float(np.float64(hi)))}
