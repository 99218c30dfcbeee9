"""Short, bounded version of benchmarks/fuzz_api.py (issue 15): random volumes, transfer functions, floors,
rotations, sizes and centres give a finite image or a clear error from fvr_core, and refined images of smooth
volumes equal their closed-form projection (about a minute)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from fvr_core import FourierRenderer, TransferFunction, Volume, named_view, view_from_angles
from fvr_core.reference import gaussian_blobs, gaussian_blobs_projection, relative_error

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "fuzz_api.py"
_spec = importlib.util.spec_from_file_location("fvr_fuzz_api", _PATH)
fuzz = importlib.util.module_from_spec(_spec)
sys.modules["fvr_fuzz_api"] = fuzz
_spec.loader.exec_module(fuzz)


@settings(max_examples=25, deadline=None, database=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(case=fuzz.cases())
def test_api_gives_an_image_or_a_clear_error(case) -> None:
    fuzz.run_case(case)  # raises ApiBug, with the reason, for any other outcome


@pytest.mark.parametrize(
    "spacing, direction, rotation",
    [
        ((1.0, 1.0, 1.0), np.eye(3), named_view("anterior")),
        ((0.7, 1.3, 1.0), np.eye(3), view_from_angles(30.0, 20.0)),
        ((1.1, 0.9, 2.0), named_view("left"), view_from_angles(-70.0, 45.0)),
    ],
)
def test_refined_images_equal_the_closed_form_projection(spacing, direction, rotation) -> None:
    """An oracle independent of the slice and of the reference's interpolation: Gaussians have closed-form line
    integrals. The refined image matches them to 1e-3 (2e-5 to 3e-5 measured); the interpolating reference
    (fvr_core.reference.exact_projection) is itself 3 % off on these blobs."""
    shape = (24, 22, 20)
    blobs = [(1.0, (11.0, 10.5, 9.0), 2.0), (0.5, (13.0, 9.0, 11.0), 1.6)]
    volume = Volume(gaussian_blobs(shape, blobs).astype(np.float32), spacing=spacing, direction=direction)
    renderer = FourierRenderer(volume, n_spectra=4, image_size=64, cache=None)
    tf = TransferFunction.threshold(-1e30)  # keeps everything
    renderer.refine(tf)
    frame = renderer.render(rotation, tf)
    assert relative_error(frame.image, gaussian_blobs_projection(volume, blobs, frame.geometry)) < 1e-3
    # zoomed and off-centre (rendered on a larger working image, issue 15 item 8): the same agreement
    zoomed = renderer.render(
        rotation,
        tf,
        image_size=40,
        pixel_size=frame.geometry.pixel_size / 2,
        centre=volume.center + np.array([3.0, -2.0, 1.0]),
    )
    assert relative_error(zoomed.image, gaussian_blobs_projection(volume, blobs, zoomed.geometry)) < 1e-3


def test_a_boolean_mask_is_a_volume_of_zeros_and_ones() -> None:
    mask = np.zeros((8, 9, 10), bool)
    mask[2:6, 3:7, 4:8] = True
    volume = Volume(mask)
    assert volume.data.dtype == np.uint8 and volume.data.max() == 1
