"""Issue 14: images against an oracle that is exact by construction: Gaussian blobs, whose line integrals have a
closed form (fvr_core.reference.gaussian_blobs_projection)."""

from __future__ import annotations

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, named_view
from fvr_core.reference import gaussian_blobs, gaussian_blobs_projection, relative_error

BLOBS = [(14.8, (30.0, 30.0, 30.0), 4.83), (3.0, (22.0, 35.0, 28.0), 3.0)]


@pytest.fixture(scope="module")
def blob_volume() -> Volume:
    """Values 1.1e-24..14.8 in float32, as in the issue's report (a sum of Gaussians on a 60^3 grid)."""
    return Volume(gaussian_blobs((60, 60, 60), BLOBS).astype(np.float32))


@pytest.mark.parametrize("floor", [0.0, 1e-30, None])
def test_a_floor_just_below_the_data_minimum_keeps_the_image(blob_volume, floor) -> None:
    """``--floor 0`` with values from 1e-24 made the first node's basis functions 1e20 times the rest: dragged
    (unrefined) frames were 9x to 6000x off while the estimate said 0.0 %. Now every floor gives the same image."""
    r = FourierRenderer(blob_volume, floor=floor, image_size=64, cache=None)
    tf = TransferFunction.threshold(-1.0)  # keeps every value: the image is the projection of value - floor
    frame = r.render(named_view("left"), tf)
    exact = gaussian_blobs_projection(blob_volume, BLOBS, frame.geometry)  # value - floor = value here
    assert relative_error(frame.image, exact) < 1e-2  # 0.26 % measured for each floor
    r.refine(tf)
    refined = r.render(named_view("left"), tf)
    assert relative_error(refined.image, exact) < 1e-3
