"""Tests of the CT head phantom: geometry, HU values, orientation (no Qt)."""

import numpy as np
import pytest

from fvr_core import Volume
from fvr_core.phantom import head_phantom

SMALL = (48, 48, 42)
SMALL_SPACING = (4.0, 4.0, 5.0)  # the default 192 x 192 x 210 mm field of view


@pytest.fixture(scope="module")
def small() -> Volume:
    return head_phantom(SMALL, SMALL_SPACING)


def _value_at(vol: Volume, xyz) -> float:
    ijk = np.rint(vol.index_from_world(np.asarray(xyz, dtype=float))).astype(int)
    return float(vol.data[tuple(ijk)])


def test_geometry_and_metadata(small: Volume) -> None:
    assert small.shape == SMALL
    assert small.data.dtype == np.int16
    assert small.spacing == SMALL_SPACING
    assert small.units == "HU" and small.modality == "CT" and small.name == "sample head phantom"
    np.testing.assert_allclose(small.direction, np.eye(3))
    np.testing.assert_allclose(small.center, 0.0, atol=1e-9)  # volume centre at the world origin


def test_default_shape() -> None:
    vol = head_phantom()
    assert vol.shape == (160, 160, 140)
    assert vol.spacing == (1.2, 1.2, 1.5)
    lo, hi = vol.value_range()
    assert -1024 <= lo < -950 and 2400 < hi <= 3071


def test_tissue_values(small: Volume) -> None:
    d = small.data
    assert np.all(np.abs(d[0, 0, :] + 1000) < 60)  # air in a corner column
    assert abs(_value_at(small, (0, 5, 10)) - 35) < 60  # brain at the centre of the cranium
    # a ray from the centre to the left side crosses the skull (bone) and ends in air
    j, k = np.rint(small.index_from_world(np.array([0.0, 5.0, 10.0])))[1:].astype(int)
    row = d[:, j, k].astype(float)
    assert row[row.size // 2 :].max() > 1000 and row[: row.size // 2].max() > 1000  # both sides of the skull
    assert row[-1] < -900 and row[0] < -900
    # dense structures (teeth, petrous bone) exist
    assert np.count_nonzero(d > 2000) > 0
    # soft tissue dominates bone
    soft = np.count_nonzero((d > -200) & (d < 200))
    bone = np.count_nonzero(d > 700)
    assert soft > 3 * bone > 0


def test_orientation_face_anterior_head_superior(small: Volume) -> None:
    body = small.data > -500
    assert not body[0].any() and not body[-1].any() and not body[:, 0].any() and not body[:, -1].any()
    assert not body[:, :, -1].any()  # the head fits in the box (the neck leaves through the bottom)

    # anterior (-y): only the nose reaches far forward, at the midline; posterior (+y): the wide back of the head
    def width(y: float) -> float:
        xs = np.arange(-90, 91, 2.0)
        inside = [x for x in xs if _value_at(small, (x, y, 0)) > -500]
        return max(inside) - min(inside) if inside else 0.0

    assert 0 < width(-86) < 30
    assert width(76) > 60
    assert _value_at(small, (0, -86, -2)) > -500
    assert _value_at(small, (40, -86, -2)) < -900
    # the skull is closed at the top (superior, +z) and the neck continues below
    top = [_value_at(small, (0, 5, z)) for z in np.arange(60, 100, 5.0)]
    assert max(top) > 1000
    assert _value_at(small, (0, 18, -95)) > -500


def test_deterministic_and_noise() -> None:
    a = head_phantom(SMALL, SMALL_SPACING)
    b = head_phantom(SMALL, SMALL_SPACING)
    np.testing.assert_array_equal(a.data, b.data)
    quiet = head_phantom(SMALL, SMALL_SPACING, noise=0.0)
    diff = a.data.astype(float) - quiet.data
    assert 3 < diff.std() < 20


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"shape": (4, 48, 48)}, "shape"),
        ({"spacing": (1.0, -1.0, 1.0)}, "spacing"),
        ({"noise": -1.0}, "noise"),
    ],
)
def test_bad_arguments(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        head_phantom(**kwargs)
