"""Arcball maths and orientation labels (no display needed)."""

import math

import numpy as np
import pytest

from app.canvas import nice_scale_length, orientation_labels
from app.trackball import apply_camera_rotation, arcball_point, drag_rotation, roll_rotation, window_after_drag
from fvr_core import named_view
from fvr_core.views import quaternion_to_matrix


def test_arcball_point_on_the_front_hemisphere() -> None:
    p = arcball_point(100, 100, 200, 200)
    np.testing.assert_allclose(p, [0, 0, -1])  # the centre faces the viewer (view direction is +z)
    q = arcball_point(1000, 100, 200, 200)
    assert np.linalg.norm(q) == pytest.approx(1.0) and q[2] == 0.0  # outside: on the rim


def test_drag_moves_the_point_under_the_cursor() -> None:
    a = arcball_point(100, 100, 200, 200)
    b = arcball_point(150, 120, 200, 200)
    q = drag_rotation(a, b)
    np.testing.assert_allclose(quaternion_to_matrix(q) @ a, b, atol=1e-12)


def test_dragging_right_by_a_quarter_turn_shows_the_patients_right() -> None:
    a = np.array([0.0, 0.0, -1.0])
    b = np.array([1.0, 0.0, 0.0])  # the front point dragged to the right rim: 90 degrees
    r = apply_camera_rotation(named_view("anterior"), drag_rotation(a, b))
    np.testing.assert_allclose(r, named_view("right"), atol=1e-9)


def test_roll_turns_in_the_image_plane() -> None:
    r0 = named_view("anterior")
    r = apply_camera_rotation(r0, roll_rotation(math.pi / 2))
    np.testing.assert_allclose(r[:, 2], r0[:, 2], atol=1e-12)
    np.testing.assert_allclose(r[:, 0], -r0[:, 1], atol=1e-12)  # the object turned clockwise on screen


@pytest.mark.parametrize(
    "view, expected",
    [
        ("anterior", {"right": "L", "left": "R", "top": "S", "bottom": "I"}),
        ("left", {"right": "P", "left": "A", "top": "S", "bottom": "I"}),
        ("superior", {"right": "R", "left": "L", "top": "A", "bottom": "P"}),
    ],
)
def test_orientation_labels(view, expected) -> None:
    assert orientation_labels(named_view(view)) == expected


def test_oblique_labels_list_two_letters() -> None:
    c = math.cos(math.radians(30))
    s = math.sin(math.radians(30))
    r = np.column_stack([[c, -s, 0], [0, 0, -1], [s, c, 0]])  # right leans L and a little A
    assert orientation_labels(r)["right"] == "LA"


def test_nice_scale_length() -> None:
    assert nice_scale_length(0.5, 120) == 50.0
    assert nice_scale_length(0.37, 100) == 20.0
    assert nice_scale_length(0.0, 100) == 0.0


def test_window_level_drag_widens_right_and_raises_the_level_down() -> None:
    lo, hi = window_after_drag((0.0, 10.0), 400, 0, 400)  # a whole widget to the right: width x e^2
    assert hi - lo == pytest.approx(10.0 * math.e**2) and (lo + hi) / 2 == pytest.approx(5.0)
    lo, hi = window_after_drag((0.0, 10.0), -200, 0, 400)  # half to the left: width / e
    assert hi - lo == pytest.approx(10.0 / math.e)
    lo, hi = window_after_drag((0.0, 10.0), 0, 100, 400)  # a quarter down: level + width / 4
    assert (lo + hi) / 2 == pytest.approx(7.5) and hi - lo == pytest.approx(10.0)
    lo, hi = window_after_drag((0.0, 10.0), -4000, -4000, 400)  # far left and up: narrow but positive
    assert hi > lo and (lo + hi) / 2 == pytest.approx(-95.0)
