"""A deterministic CT-like head phantom in Hounsfield units, for demos, tests and benchmarks (no files needed).

The anatomy is defined in millimetres in patient LPS coordinates (+x Left, +y Posterior, +z Superior), centred
on the volume centre, so a coarser ``shape`` with a proportionally larger ``spacing`` shows the same head:
an air background (-1000 HU), a skin/fat shell (about -100 HU), soft tissue and brain (about 40 HU) with
ventricles, a skull shell 5-9 mm thick (diploe about 1250 HU between cortical tables about 1850 HU) closed by
a skull base, orbits with eye globes, nasal and maxillary air spaces, a nose and chin facing anterior (-y), a
mandible, dense teeth and petrous bones (about 2500 HU) low in the head, a cervical spine and ears. A blur
of under a voxel gives partial-volume edges, and mild Gaussian noise from a fixed seed is added.
"""

from __future__ import annotations

import numpy as np

from .volume import Volume

__all__ = ["head_phantom"]

AIR_HU = -1000.0
FAT_HU = -100.0
SOFT_HU = 40.0
BRAIN_HU = 35.0
CSF_HU = 8.0
DIPLOE_HU = 1250.0
CORTICAL_HU = 1850.0
DENSE_HU = 2500.0
VERTEBRA_HU = 900.0


def _ellipsoid_distance(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, centre: tuple[float, float, float], radii: tuple[float, float, float]
) -> np.ndarray:
    """Approximate signed distance (mm, negative inside) to an axis-aligned ellipsoid's surface."""
    cx, cy, cz = centre
    ax, ay, az = radii
    r = np.sqrt(((x - cx) / ax) ** 2 + ((y - cy) / ay) ** 2 + ((z - cz) / az) ** 2)
    return (r - 1.0) * min(radii)


def head_phantom(
    shape: tuple[int, int, int] = (160, 160, 140),
    spacing: tuple[float, float, float] = (1.2, 1.2, 1.5),
    noise: float = 8.0,
    seed: int = 12345,
) -> Volume:
    """A CT-like head in HU, superior up (+z) and the face towards anterior (-y).

    Parameters
    ----------
    shape : (Ni, Nj, Nk) tuple of int, optional
        Voxels along i (patient left, +x), j (posterior, +y) and k (superior, +z); each >= 8.
    spacing : (3,) tuple of float, optional
        Voxel size in mm along i, j, k. The default field of view is 192 x 192 x 210 mm.
    noise : float, optional
        Standard deviation of the additive Gaussian noise in HU (0 for none).
    seed : int, optional
        Seed of the noise, so the phantom is the same on every call.

    Returns
    -------
    Volume
        int16 data in HU (``units='HU'``, ``modality='CT'``, ``name='sample head phantom'``), identity
        direction, origin chosen so the volume centre is the world origin.
    """
    shape_t = tuple(int(n) for n in shape)
    if len(shape_t) != 3 or min(shape_t) < 8:
        raise ValueError(f"`shape` must be 3 sizes of at least 8 voxels, got {shape}")
    spacing_t = tuple(float(s) for s in spacing)
    if len(spacing_t) != 3 or not all(np.isfinite(s) and s > 0 for s in spacing_t):
        raise ValueError(f"`spacing` must be 3 finite positive numbers in mm, got {spacing}")
    if not (np.isfinite(noise) and noise >= 0):
        raise ValueError(f"`noise` must be a finite standard deviation >= 0 in HU, got {noise}")

    origin = tuple(-(n - 1) / 2.0 * s for n, s in zip(shape_t, spacing_t))
    x, y, z = (
        (o + s * np.arange(n, dtype=np.float32)).reshape([-1 if a == ax else 1 for a in range(3)])
        for ax, (o, s, n) in enumerate(zip(origin, spacing_t, shape_t))
    )
    z = z + 8.0  # the anatomy below is laid out 8 mm high; this centres the head in the default box
    ell = lambda c, r: _ellipsoid_distance(x, y, z, c, r)  # noqa: E731

    out = np.full(shape_t, AIR_HU, dtype=np.float32)

    # ---- body outline: cranium, lower face, nose, chin, neck, ears (union of signed distances)
    d_body = np.minimum.reduce(
        [
            ell((0, 4, 15), (72, 84, 92)),  # cranium and scalp
            ell((0, -26, -38), (54, 54, 50)),  # lower face and cheeks
            ell((0, -80, -8), (10, 12, 22)),  # nose
            ell((0, -66, -74), (22, 16, 16)),  # chin
            ell((75, 8, 2), (6, 13, 20)),  # left ear
            ell((-75, 8, 2), (6, 13, 20)),  # right ear
        ]
    )
    neck = np.sqrt((x / 48.0) ** 2 + ((y - 18) / 52.0) ** 2) - 1.0
    d_body = np.minimum(d_body, np.where(z < -40, neck * 48.0, np.inf))
    out[d_body <= 0] = FAT_HU
    out[d_body <= -4.0] = SOFT_HU

    # ---- skull: an ellipsoidal shell 5-9 mm thick (thicker at the back and the vertex), open below
    d_skull = ell((0, 5, 18), (66, 78, 85))
    theta = np.arctan2(y - 5, x)
    thickness = 7.0 + 1.2 * np.tanh((y - 5) / 40.0) + 0.6 * np.sin(3 * theta) + 0.5 * np.clip((z - 18) / 90.0, -1, 1)
    cranium = z > -30.0 + 0.25 * (y - 5)  # the skull base slopes up towards the back
    shell = (d_skull <= 0) & (d_skull >= -thickness) & cranium
    depth = np.clip(-d_skull / thickness, 0.0, 1.0)  # 0 outer surface .. 1 inner surface
    table = (depth < 0.3) | (depth > 0.7)
    bone = np.where(table, CORTICAL_HU + 50.0 * np.sin(2 * theta + 0.05 * z), DIPLOE_HU)
    out = np.where(shell, bone, out)
    inside = (d_skull < -thickness) & cranium
    out[inside] = BRAIN_HU
    # skull base: a bony floor closing the cranium along its sloping lower edge
    base = np.abs(z - (-30.0 + 0.25 * (y - 5))) <= 2.0
    out[(d_skull <= 0) & base & (d_skull >= -40.0)] = CORTICAL_HU - 650.0
    for sx in (-1, 1):  # lateral ventricles
        out[ell((sx * 9, 2, 26), (6, 24, 12)) <= 0] = CSF_HU

    # ---- orbits (fat with an eye globe) cut through the front of the skull
    for sx in (-1, 1):
        out[ell((sx * 30, -55, 14), (16, 16, 15)) <= 0] = FAT_HU + 10.0
        out[ell((sx * 30, -60, 14), (11, 11, 11)) <= 0] = 10.0

    # ---- facial bones: nasal bone, maxilla and mandible arcs, teeth
    arc = (x / 40.0) ** 2 + ((y + 20) / 44.0) ** 2
    front = y < -20
    out[(arc >= 0.72) & (arc <= 1.0) & front & (z >= -48) & (z <= -30)] = CORTICAL_HU - 300.0  # maxilla
    out[(arc >= 0.70) & (arc <= 1.0) & front & (z >= -80) & (z <= -62)] = CORTICAL_HU - 200.0  # mandible
    for z0, z1 in ((-60, -51), (-52, -44)):  # lower and upper teeth
        out[(arc >= 0.76) & (arc <= 0.96) & front & (z >= z0) & (z <= z1)] = DENSE_HU
    out[ell((0, -74, 6), (5, 6, 10)) <= 0] = CORTICAL_HU - 400.0  # nasal bone
    # ---- air: nasal cavity and maxillary sinuses
    out[ell((0, -52, -12), (10, 22, 20)) <= 0] = AIR_HU + 50.0
    for sx in (-1, 1):
        out[ell((sx * 24, -42, -18), (11, 14, 12)) <= 0] = AIR_HU + 80.0
        # petrous bones: dense ridges at the skull base
        out[ell((sx * 34, 12, -12), (18, 8, 8)) <= 0] = DENSE_HU
        out[ell((sx * 56, 10, -30), (8, 10, 12)) <= 0] = CORTICAL_HU - 500.0  # mastoids

    # ---- cervical spine: vertebral bodies with discs, behind the pharynx
    spine = (np.sqrt(x**2 + (y - 22) ** 2) <= 12.0) & (z < -34)
    disc = np.mod(z + 200.0, 16.0) < 4.0
    out = np.where(spine, np.where(disc, 80.0, VERTEBRA_HU), out)
    out[(np.sqrt(x**2 + (y + 8) ** 2) <= 8.0) & (z < -60) & (d_body < -4)] = AIR_HU + 100.0  # pharynx

    from scipy.ndimage import gaussian_filter

    # partial-volume blur: about 1 mm, at most 0.7 voxel (coarse phantoms stay sharp enough to test)
    out = gaussian_filter(out, sigma=[min(0.7, 1.0 / s) for s in spacing_t], mode="nearest")
    if noise > 0:
        rng = np.random.default_rng(seed)
        out += rng.normal(0.0, noise, size=shape_t).astype(np.float32)
    data = np.clip(np.rint(out), -1024, 3071).astype(np.int16)
    return Volume(
        data,
        spacing=spacing_t,
        origin=(origin[0], origin[1], origin[2]),
        direction=np.eye(3),
        units="HU",
        modality="CT",
        name="sample head phantom",
        meta={"source": "fvr_core.phantom.head_phantom"},
    )
