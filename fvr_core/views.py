"""View rotations in world (patient LPS) coordinates.

A view is a proper rotation matrix R (3x3, det +1) whose columns are the world directions of
the image's right (along a row), down (along a column) and the viewing direction (into the screen).
Named views are patient directions: ``anterior`` looks at the patient's face (viewing direction +y, towards
posterior) with the head up and the patient's left on the image's right (radiological convention).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "NAMED_VIEWS",
    "named_view",
    "view_from_angles",
    "check_rotation",
    "quaternion_to_matrix",
    "matrix_to_quaternion",
    "quaternion_multiply",
    "axis_angle_quaternion",
]

_L, _P, _S = np.eye(3)

# columns: right, down, view direction
NAMED_VIEWS: dict[str, np.ndarray] = {
    "anterior": np.column_stack([_L, -_S, _P]),
    "posterior": np.column_stack([-_L, -_S, -_P]),
    "left": np.column_stack([_P, -_S, -_L]),
    "right": np.column_stack([-_P, -_S, _L]),
    "superior": np.column_stack([-_L, _P, -_S]),
    "inferior": np.column_stack([_L, _P, _S]),
}


def named_view(name: str) -> np.ndarray:
    """The rotation of a named patient view: anterior, posterior, left, right, superior or inferior."""
    try:
        return NAMED_VIEWS[name.lower()].copy()
    except KeyError:
        raise ValueError(f"unknown view {name!r}; choose one of {', '.join(NAMED_VIEWS)}") from None


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    return quaternion_to_matrix(axis_angle_quaternion(axis, angle))


def view_from_angles(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """The anterior view turned by ``azimuth`` about the patient's superior axis, then tilted by ``elevation``.

    Positive azimuth moves the camera from the patient's front towards the patient's left (90 gives the
    ``left`` view); positive elevation raises the camera towards the head (90 looks down from superior).
    """
    if not (math.isfinite(azimuth_deg) and math.isfinite(elevation_deg)):
        raise ValueError("azimuth and elevation must be finite numbers of degrees")
    base = NAMED_VIEWS["anterior"]
    az = _rot(_S, math.radians(azimuth_deg))
    r1 = az @ base
    el = _rot(r1[:, 0], math.radians(-elevation_deg))  # about the image's right axis
    return el @ r1


def check_rotation(r: np.ndarray, *, atol: float = 1e-4) -> np.ndarray:
    """Validate a 3x3 rotation (orthonormal, det +1) and return it re-orthonormalised as float64."""
    try:
        r = np.asarray(r, dtype=float)
    except (TypeError, ValueError):
        text = " ".join(repr(r).split())
        raise ValueError(
            f"the view `rotation` must be a 3x3 matrix of numbers, got {text[:80]}; for a named view "
            "use fvr_core.named_view(name)"
        ) from None
    if r.shape != (3, 3):
        raise ValueError(f"a view rotation must be a 3x3 matrix, got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("the view rotation contains NaN or infinite numbers; give 9 finite numbers")
    if not np.allclose(r.T @ r, np.eye(3), atol=atol):
        raise ValueError("the view rotation is not orthonormal: its columns must be unit vectors at right angles")
    if np.linalg.det(r) < 0:
        raise ValueError("the view rotation is a reflection (det -1): right x down must equal the viewing direction")
    u, _, vt = np.linalg.svd(r)
    return u @ vt


# --------------------------------------------------------------------------------- quaternions (w, x, y, z)
def axis_angle_quaternion(axis: np.ndarray, angle: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation by ``angle`` radians about ``axis`` (right-hand rule)."""
    axis = np.asarray(axis, dtype=float)
    n = np.linalg.norm(axis)
    if n < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    s = math.sin(angle / 2.0) / n
    return np.array([math.cos(angle / 2.0), axis[0] * s, axis[1] * s, axis[2] * s])


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (apply b first, then a)."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a (not necessarily normalised) quaternion (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix."""
    r = check_rotation(r)
    tr = np.trace(r)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    qa = np.asarray(q, dtype=float)
    qa /= np.linalg.norm(qa)
    return qa if qa[0] >= 0 else -qa
