"""Default display settings per modality."""

from __future__ import annotations

import numpy as np

from ..volume import Volume

#: Air in Hounsfield units: the floor of CT volumes in HU (anything below, e.g. -2048 padding, is clipped).
HU_FLOOR = -1024.0
#: Upper end of the usual 12-bit CT range in HU.
HU_CEILING = 3071.0


def default_display(volume: Volume) -> dict:
    """Default value floor and window for a volume.

    CT in Hounsfield units: ``floor = -1024`` (air) and ``window = (-1024, min(max, 3071))``. Anything else:
    ``floor`` = the data minimum and ``window = (min, max)``.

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
        if top > HU_FLOOR:
            return {"floor": HU_FLOOR, "window": (HU_FLOOR, top)}
    if not hi > lo:
        hi = lo + 1.0
    return {"floor": lo, "window": (lo, float(np.float64(hi)))}
