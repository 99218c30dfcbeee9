"""RenderService / RenderWorker with a real renderer: latest wins, stale frames dropped, failures, cancel."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from app.jobs import GIL_SWITCH_INTERVAL_S, FailureKind, share_the_gil_often
from fvr_core import RenderRequest, TransferFunction, named_view

pytestmark = pytest.mark.gui  # queued signals need a running Qt event loop (qtbot)


@pytest.fixture()
def service(qtbot, qapp):
    from app.service import RenderService

    svc = RenderService()
    yield svc
    svc.shutdown()


def install(qtbot, service, volume, **kwargs):
    from app.jobs import PrepareJob

    with qtbot.waitSignal(service.volume_changed, timeout=60_000) as blocker:
        service.open(PrepareJob(volume, image_size=64, **kwargs))
    return blocker.args[0]


def test_requests_are_coalesced_latest_wins(qtbot, service, small_phantom) -> None:
    info = install(qtbot, service, small_phantom)
    assert info.shape == small_phantom.shape and info.n_spectra == 9
    frames = []
    service.frame_ready.connect(frames.append)
    requests = [
        RenderRequest(named_view("anterior"), TransferFunction.threshold(float(tau)), "final")
        for tau in np.linspace(-500, 1500, 30)
    ]
    for req in requests:  # a burst faster than any render: one goes, the rest overwrite one slot
        service.request(req)
    qtbot.waitUntil(lambda: service.idle and frames and frames[-1].request_id == requests[-1].id, timeout=30_000)
    assert [f.request_id for f in frames] == [requests[0].id, requests[-1].id]
    assert frames[-1].transfer == requests[-1].transfer


def test_diagnostics_follow_final_frames(qtbot, service, small_phantom) -> None:
    install(qtbot, service, small_phantom)
    with qtbot.waitSignal(service.diagnostics_ready, timeout=30_000) as blocker:
        service.request(RenderRequest(named_view("left"), TransferFunction.threshold(300.0), "final"))
    diag = blocker.args[0]
    values, wt = diag["effective_weight"]
    assert values.shape == wt.shape and values.size > 100
    assert 0 <= diag["image_relative_error"] < 0.2 and diag["paper_bound"] > 0


def test_stale_frames_of_an_old_volume_are_dropped(qtbot, service, small_phantom) -> None:
    import threading

    from PySide6.QtCore import QTimer

    from app.jobs import PrepareJob
    from fvr_core.phantom import head_phantom

    install(qtbot, service, small_phantom)
    shown, failed, changed = [], [], []
    service.frame_ready.connect(shown.append)
    service.render_failed.connect(lambda rid, *_: failed.append(rid))
    service.volume_changed.connect(changed.append)
    # the render thread is held busy (a gate in its own event queue) while the next volume is built, so that
    # `first` and then the installation wait in its queue, in that order, whatever the machine's speed
    gate = threading.Event()
    QTimer.singleShot(0, service._render_worker, lambda: gate.wait(60))
    first = RenderRequest(named_view("anterior"), TransferFunction.threshold(300.0), "final")
    service.request(first)
    tiny = head_phantom((24, 24, 24), (8.0, 8.0, 8.75))
    with qtbot.waitSignal(service._prepare_worker.prepared, timeout=60_000):
        service.open(PrepareJob(tiny, image_size=64))
    # sent while `first` is in flight, so it goes out when `first`'s frame arrives: after the installation,
    # which is already queued, yet carrying the old volume's state: stale
    old_state = RenderRequest(named_view("left"), TransferFunction.threshold(100.0), "final")
    service.request(old_state)
    assert not changed, "the installation must wait behind the held render thread"
    gate.set()
    qtbot.waitUntil(lambda: bool(changed), timeout=60_000)
    qtbot.waitUntil(lambda: service.idle and service.stale_dropped == 1, timeout=30_000)
    assert [f.request_id for f in shown] == [first.id]  # the old volume's frame, shown before the switch
    assert service.info.shape == (24, 24, 24)
    fresh = RenderRequest(named_view("left"), TransferFunction.threshold(100.0), "final")
    with qtbot.waitSignal(service.frame_ready, timeout=30_000) as blocker:
        service.request(fresh)
    assert blocker.args[0].request_id == fresh.id and not failed


def test_a_failed_request_releases_the_slot(qtbot, service, small_phantom) -> None:
    install(qtbot, service, small_phantom)
    bad = RenderRequest(named_view("anterior"), TransferFunction.threshold(0.0), "final", 4)  # too small
    good = RenderRequest(named_view("anterior"), TransferFunction.threshold(0.0), "final")
    frames = []
    service.frame_ready.connect(frames.append)
    with qtbot.waitSignal(service.render_failed, timeout=30_000) as blocker:
        service.request(bad)
        service.request(good)  # waits behind the bad one
    assert blocker.args[0] == bad.id and "image_size" in blocker.args[1]
    assert blocker.args[2] is FailureKind.RENDER
    qtbot.waitUntil(lambda: service.idle and bool(frames), timeout=30_000)
    assert [f.request_id for f in frames] == [good.id]  # the waiting request went out after the failure


def test_cancel_preparation(qtbot, service, small_phantom) -> None:
    from app.jobs import PrepareJob
    from fvr_core.phantom import head_phantom

    install(qtbot, service, small_phantom)
    progress = []
    service.prepare_progress.connect(lambda f, m: progress.append(f))
    job = PrepareJob(lambda: head_phantom(), label="big phantom")
    service.open(job)
    qtbot.waitUntil(lambda: any(f > 0.12 for f in progress), timeout=60_000)  # building spectra now
    with qtbot.waitSignal(service.prepare_cancelled, timeout=15_000):
        service.cancel_prepare()
    assert job.cancel.is_set() and service.preparing is None
    assert service.info.shape == small_phantom.shape  # the old spectra are still in use
    with qtbot.waitSignal(service.frame_ready, timeout=30_000):
        service.request(RenderRequest(named_view("anterior"), TransferFunction.threshold(0.0), "final"))


def test_failed_preparation_reports_a_message(qtbot, service, tmp_path) -> None:
    from app.jobs import PrepareJob

    with qtbot.waitSignal(service.prepare_failed, timeout=30_000) as blocker:
        service.open(PrepareJob(str(tmp_path / "missing.nrrd")))
    assert "missing.nrrd" in blocker.args[0]


def test_refinement_yields_to_new_requests(qtbot, service) -> None:
    from fvr_core.phantom import head_phantom

    install(qtbot, service, head_phantom((96, 96, 84), (2.0, 2.0, 2.5)))
    tf = TransferFunction.threshold(400.0)
    cancelled = []
    service.refine_cancelled.connect(lambda: cancelled.append(True))
    assert service.refine(RenderRequest(named_view("anterior"), tf, "final"))
    assert service.refining
    nxt = RenderRequest(named_view("anterior"), TransferFunction.threshold(500.0), "final")
    with qtbot.waitSignal(service.frame_ready, timeout=30_000) as blocker:
        service.request(nxt)  # interrupts the refinement (or follows it if it was already done)
    assert blocker.args[0].request_id == nxt.id
    ref = RenderRequest(named_view("anterior"), tf, "final")
    with qtbot.waitSignal(service.frame_ready, timeout=60_000) as blocker:
        assert service.refine(ref)
    assert blocker.args[0].request_id == ref.id and service.is_refined(blocker.args[0])


def test_a_new_volume_frees_the_old_renderer_and_its_view(qtbot, service, small_phantom) -> None:
    """The render thread holds the View of its last frame; a View holds its renderer, so installing the next
    volume must drop both, or the old spectra stay in memory (by reference count: no cycle collection needed)."""
    import gc
    import weakref

    from fvr_core.phantom import head_phantom

    install(qtbot, service, small_phantom)
    worker = service._render_worker
    with qtbot.waitSignal(service.frame_ready, timeout=30_000):
        service.request(RenderRequest(named_view("left"), TransferFunction.threshold(300.0), "final"))
    old = weakref.ref(worker._renderer)
    assert worker._view is not None and worker._view.renderer is old()
    gc.disable()
    try:
        install(qtbot, service, head_phantom((24, 24, 24), (8.0, 8.0, 8.75)))
        qtbot.waitUntil(lambda: old() is None, timeout=10_000)
    finally:
        gc.enable()
    with qtbot.waitSignal(service.frame_ready, timeout=30_000) as blocker:
        service.request(RenderRequest(named_view("left"), TransferFunction.threshold(300.0), "final"))
    assert blocker.args[0].geometry.shape == (64, 64) and worker._view.renderer is worker._renderer


def test_shutdown_frees_the_renderer_and_its_view(qtbot, qapp, small_phantom) -> None:
    """After shutdown() nothing of the service holds the spectra: neither the renderer nor the View of the
    last frame (which holds its renderer)."""
    import gc
    import weakref

    from app.service import RenderService

    svc = RenderService()
    install(qtbot, svc, small_phantom)
    with qtbot.waitSignal(svc.frame_ready, timeout=30_000):
        svc.request(RenderRequest(named_view("left"), TransferFunction.threshold(300.0), "final"))
    old = weakref.ref(svc._render_worker._renderer)
    gc.disable()
    try:
        svc.shutdown()
        assert old() is None
    finally:
        gc.enable()


def test_the_workers_hand_the_gil_to_the_gui_thread_within_2_ms(qtbot, service) -> None:
    """With the workers started, a thread waiting for the GIL gets it after at most 2 ms (CPython's default is 5
    ms: Pillow's GIF encoder in the render thread then kept the GUI thread waiting 35-56 ms; bench_gui's turntable
    phase measures the stall), and the setting never lengthens a shorter interval chosen by the host."""

    assert GIL_SWITCH_INTERVAL_S <= 0.002
    assert sys.getswitchinterval() <= GIL_SWITCH_INTERVAL_S + 1e-9
    old = sys.getswitchinterval()
    try:
        sys.setswitchinterval(0.0005)
        share_the_gil_often()
        assert sys.getswitchinterval() == pytest.approx(0.0005)
        sys.setswitchinterval(0.005)
        share_the_gil_often()
        assert sys.getswitchinterval() == pytest.approx(GIL_SWITCH_INTERVAL_S)
    finally:
        sys.setswitchinterval(old)
