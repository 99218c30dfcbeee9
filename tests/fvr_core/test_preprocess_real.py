"""Preprocessing a real clinical CT (the Visible Human head, 512 x 512 x 234): progress moves at least once
a second and a cancel is answered within a second in every phase, refinement included.

Slow (a full build of the head, then one partial build per phase); skipped without the shared data.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from fvr_core import FourierRenderer, PreprocessCancelled, TransferFunction
from fvr_core.io import load_volume
from fvr_testdata import data_file

pytestmark = pytest.mark.slow

HEAD = "visible_human_female_head_512x512x234_HU.nrrd"
#: the constructor's phases as its progress messages name them, in order
PHASES = (
    "analysing values",
    "grouping voxels by value",
    "fitting the value basis",
    "allocating memory",
    "transforming",
)
ANSWER_S = 1.0  # a cancel is answered, and progress moves, within this


@pytest.fixture(scope="module")
def head():
    return load_volume(data_file(HEAD))


def test_progress_moves_at_least_once_a_second_and_refinement_cancels_fast(head):
    stamps: list[tuple[float, str]] = []
    t0 = time.perf_counter()
    r = FourierRenderer(head, progress=lambda f, m: stamps.append((time.perf_counter(), m)))
    stamps.append((time.perf_counter(), "returned"))
    times = np.array([t0] + [t for t, _ in stamps])
    gaps = np.diff(times)
    worst = int(np.argmax(gaps))
    assert gaps.max() <= ANSWER_S, (
        f"no progress for {gaps.max():.2f} s before {stamps[worst][1]!r} (build {times[-1] - t0:.1f} s)"
    )
    seen = [m for _, m in stamps]
    for phase in PHASES:
        assert phase in seen, f"the build never said {phase!r}"

    tf = TransferFunction.threshold(300.0)
    stamps.clear()
    r.refine(tf, progress=lambda f, m: stamps.append((time.perf_counter(), m)))
    gaps = np.diff([t for t, _ in stamps])
    assert gaps.max() <= ANSWER_S

    asked: list[float] = []

    def cancel() -> bool:
        if not asked and len(stamps) > 3:
            asked.append(time.perf_counter())
        return bool(asked)

    stamps.clear()
    with pytest.raises(PreprocessCancelled):
        r.refine(
            TransferFunction.threshold(500.0),
            progress=lambda f, m: stamps.append((time.perf_counter(), m)),
            cancel=cancel,
        )
    assert time.perf_counter() - asked[0] <= ANSWER_S
    assert r.refined_transfer is None  # its memory was reused: nothing half-built is shown as exact
    assert np.isfinite(r.render(np.eye(3), tf).image).all()


@pytest.mark.parametrize("phase", PHASES)
def test_cancel_is_answered_within_a_second_in_each_phase(head, phase):
    """Cancel is pressed (from another thread, like the GUI's) 0.3 s into ``phase``; the constructor must
    raise within a second of that moment (a thread starved of the GIL counts against the build too)."""
    pressed = threading.Event()
    due: list[float] = []

    def progress(fraction: float, message: str) -> None:
        if message == phase and not due:
            due.append(time.perf_counter() + 0.3)
            threading.Timer(0.3, pressed.set).start()

    with pytest.raises(PreprocessCancelled):
        FourierRenderer(head, progress=progress, cancel=pressed.is_set)
    done = time.perf_counter()
    assert due, f"the build never reached {phase!r}"
    assert done - due[0] <= ANSWER_S, f"cancel in {phase!r} took {done - due[0]:.2f} s"
