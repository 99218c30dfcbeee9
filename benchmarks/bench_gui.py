#!/usr/bin/env python
"""Responsiveness of the viewer: the real MainWindow, real mouse events, the real renderer in its thread.

    xvfb-run -a -s "-screen 0 1600x1000x24" python benchmarks/bench_gui.py [--volume PATH] [--seconds 5]

Loads a volume (default the 256^3 bonsai CT; ``--volume`` the Visible Human head or any file) with 9
complex spectra, then sends slider drags at 60 mouse events/s (a handle swept back and forth) and trackball
drags (a circle on the image), each ``--seconds`` long, in these phases:

* ``idle``: nothing else runs;
* ``refining``: the drag starts while the background refinement of the last threshold runs (it must yield);
* ``rebuilding``: while new spectra (other terms) are built in the background (``--no-rebuild`` skips it);
* ``turntable``: a turntable export runs (no drag: the render thread is busy; only the stall counts).

``--navigator`` opens the 3-D pane first (every phase then also moves its camera and rebuilds its threshold
surface when the threshold rests) and adds ``rotation in the 3-D pane``: the same circle dragged on the pane;
it also prints the pane's frames of each phase, with the median and longest time the GUI thread spent drawing one
(``NavigatorPane.render_ms``: in software GL that frame is the stall). ``--soft W`` gives the transfer function
a soft edge of width W (the pane then draws its translucent band too).

It reports per phase the GUI thread's longest stall (a 5 ms QTimer heartbeat measures the gaps between its
ticks; for the three longest of a phase, the GUI thread's CPU time in them and the X-ray paints and 3-D pane
frames they held), displayed frames per second (distinct frames painted) and the time from the release to the painted
final-quality frame of that state. Targets: stall <= 50 ms in every phase, >= 20 fps slider and >= 15 fps
rotation (idle), final frame <= 150 ms after the last event (idle). ``--size 0`` renders at the viewer's
automatic resolution. ``--smoke`` runs short phases on the small head phantom (for the test suite).
"""

from __future__ import annotations

import argparse
import atexit
import gc
import json
import math
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_VOLUME = ROOT.parent / "shared" / "data" / "open_scivis" / "bonsai.nii.gz"
TARGETS = {"stall_ms": 50.0, "slider_fps": 20.0, "rotation_fps": 15.0, "final_latency_ms": 150.0}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--volume", type=Path, default=DEFAULT_VOLUME)
    p.add_argument("--seconds", type=float, default=5.0, help="length of each drag phase")
    p.add_argument("--rate", type=float, default=60.0, help="mouse events per second")
    p.add_argument("--terms", type=int, default=8, help="t (t + 1 complex spectra; default 8 -> 9)")
    p.add_argument("--size", type=int, default=256, help="final image size (0: the viewer's automatic one)")
    p.add_argument("--no-rebuild", action="store_true", help="skip the phases during a rebuild of the spectra")
    p.add_argument("--turntable-frames", type=int, default=12, help="frames of the turntable phase")
    p.add_argument("--smoke", action="store_true", help="1 s phases on the small phantom")
    p.add_argument("--navigator", action="store_true", help="with the 3-D pane open (and a phase dragged in it)")
    p.add_argument(
        "--soft",
        type=float,
        default=0.0,
        help="soft-edge width of the transfer function (values; the 3-D pane then draws its translucent band)",
    )
    p.add_argument("--json", type=Path, help="also write the results here")
    p.add_argument(
        "--keep-cache",
        action="store_true",
        help="use the user's spectra cache (default: an empty temporary one, so every build is real)",
    )
    p.add_argument(
        "--sample-stacks",
        action="store_true",
        help="sample the threads' Python stacks and name what ran in the longest gap",
    )
    args = p.parse_args(argv)
    os.environ.setdefault("QT_QPA_PLATFORM", "xcb")
    import shutil
    import tempfile

    scratch_cache = None
    if not args.keep_cache:  # before fvr_core is imported: its default cache reads this once
        scratch_cache = tempfile.mkdtemp(prefix="fvr-bench-gui-cache-")
        os.environ["FVR_CACHE_DIR"] = scratch_cache
        # gigabytes of spectra: removed however the run ends (an early return or an exception too)
        atexit.register(shutil.rmtree, scratch_cache, True)

    from PySide6.QtCore import QCoreApplication, QEvent, QObject, QPoint, QPointF, QSettings, Qt, QTimer
    from PySide6.QtGui import QMouseEvent
    from PySide6.QtWidgets import QApplication, QStyle, QStyleOptionSlider

    sys.path.insert(0, str(ROOT))
    from app.main_window import MainWindow
    from fvr_core.cache import default_cache
    from fvr_core.io import load_volume

    app = QApplication.instance() or QApplication([sys.argv[0]])
    app.setOrganizationName("fvr-bench")
    QSettings.setDefaultFormat(QSettings.Format.IniFormat)
    QSettings.setPath(QSettings.Format.IniFormat, QSettings.Scope.UserScope, "/tmp/fvr-bench-settings")
    if args.smoke:
        from fvr_core.phantom import head_phantom

        volume, args.seconds = head_phantom((64, 64, 56), (3.0, 3.0, 3.75)), min(args.seconds, 1.0)
    else:
        if not args.volume.exists():
            print(f"bench_gui: {args.volume} is missing (the shared data folder)", file=sys.stderr)
            return 2
        volume = load_volume(str(args.volume))

    win = MainWindow(scripted=True)
    win.scheduler.image_size = args.size
    win.controls.terms.setValue(args.terms)
    win.show()

    def wait_for(predicate, timeout_s: float) -> bool:
        t_end = time.perf_counter() + timeout_s
        while not predicate():
            if time.perf_counter() > t_end:
                return False
            app.processEvents()
            time.sleep(0.002)
        return True

    settled = []
    win.view_settled.connect(settled.append)
    t0 = time.perf_counter()
    win.opener.open_volume(volume, getattr(volume, "name", "volume"))
    if not wait_for(lambda: settled, 600):
        print("bench_gui: the volume did not load", file=sys.stderr)
        return 1
    load_s = time.perf_counter() - t0
    info = win.state.info
    nav = win.navigator
    if args.navigator:
        built: list = []
        nav.surface_built.connect(built.append)
        nav.show()
        if nav.plotter is None or not wait_for(lambda: built, 120):
            print(f"bench_gui: the 3-D pane did not open ({nav.unavailable or 'no surface'})", file=sys.stderr)
            return 1

    # ---- instruments: heartbeat gaps, painted frames
    gaps: list[float] = []
    gap_cpu: list[float] = []  # the GUI thread's own CPU time during each gap
    last_beat = [time.perf_counter(), time.thread_time()]

    def beat() -> None:
        now, cpu = time.perf_counter(), time.thread_time()
        gaps.append(now - last_beat[0])
        gap_cpu.append(cpu - last_beat[1])
        beat_times.append(now)
        last_beat[0], last_beat[1] = now, cpu

    # garbage collections during the drags (a full collection of the app's objects stalls whichever thread
    # triggers it, and the others wait for the GIL)
    gc_pauses: list[tuple[float, int, str]] = []
    gc_start: dict[str, float] = {}

    def on_gc(phase: str, info: dict) -> None:
        if phase == "start":
            gc_start["t"] = time.perf_counter()
        elif "t" in gc_start:
            gc_pauses.append(
                (
                    time.perf_counter() - gc_start.pop("t"),
                    int(info.get("generation", -1)),
                    threading.current_thread().name,
                )
            )

    gc.callbacks.append(on_gc)
    # a sampler of the GUI thread's Python stack, to name what ran during the longest gaps
    samples: list[tuple[float, str]] = []
    sampling = threading.Event()
    main_id = threading.main_thread().ident

    def sample() -> None:
        import traceback

        me = threading.get_ident()
        while not sampling.wait(0.002):
            now = time.perf_counter()
            for ident, frame in sys._current_frames().items():
                if ident == me:
                    continue
                stack = traceback.extract_stack(frame)[-5:]
                who = "GUI" if ident == main_id else "other"
                samples.append(
                    (
                        now,
                        f"[{who}] "
                        + " < ".join(f"{Path(f.filename).name}:{f.lineno} {f.name}" for f in reversed(stack)),
                    )
                )

    if args.sample_stacks:  # off by default: the sampler's own GIL use lengthens the gaps it explains
        threading.Thread(target=sample, name="stack-sampler", daemon=True).start()
    beat_times: list[float] = []
    worst_windows: list[tuple[float, float, float, str]] = []  # (gap, start, end, phase) of each phase's longest

    def remember_worst_gap(phase: str) -> None:
        if gaps and len(beat_times) == len(gaps):
            i = int(np.argmax(gaps))
            worst_windows.append((gaps[i], beat_times[i] - gaps[i], beat_times[i], phase))

    heartbeat = QTimer()
    heartbeat.setTimerType(Qt.TimerType.PreciseTimer)
    heartbeat.setInterval(5)
    heartbeat.timeout.connect(beat)
    painted: list[tuple[float, object]] = []
    win.canvas.frame_shown.connect(lambda f: painted.append((time.perf_counter(), f)))
    # the GUI thread's long jobs, to say what each worst gap held: (start, end, "X" an X-ray paint from its update
    # request to its swap | "P" a frame of the 3-D pane's VTK window)
    jobs: list[tuple[float, float, str]] = []
    paint_start = [0.0]

    class PaintClock(QObject):
        def eventFilter(self, obj, event) -> bool:
            if event.type() in (QEvent.Type.UpdateRequest, QEvent.Type.Expose):
                paint_start[0] = time.perf_counter()
            return False

    clock = PaintClock()
    win.canvas.installEventFilter(clock)
    win.canvas.frameSwapped.connect(lambda: jobs.append((paint_start[0], time.perf_counter(), "X")))
    if args.navigator:
        pane_start = [0.0]
        nav.plotter.ren_win.AddObserver("StartEvent", lambda *_: pane_start.__setitem__(0, time.perf_counter()))
        nav.plotter.ren_win.AddObserver("EndEvent", lambda *_: jobs.append((pane_start[0], time.perf_counter(), "P")))

    def worst_gaps() -> list:
        """The three longest gaps so far: [wall ms, GUI-thread CPU ms, what ran in it]."""
        worst = [int(i) for i in np.argsort(gaps)[-3:]] if gaps else []
        return [[round(1e3 * gaps[i], 1), round(1e3 * gap_cpu[i], 1), held(i)] for i in worst]

    def held(i: int) -> str:
        """The jobs within gap i, with their ms inside it and when they began in it (e.g. 'X8@0 P21@12': an X-ray
        paint of 8 ms at its start, a pane frame of 21 ms 12 ms into it), '-' for none."""
        a, b = beat_times[i] - gaps[i], beat_times[i]
        inside = [
            f"{kind}{1e3 * (min(e, b) - max(s_, a)):.0f}@{1e3 * (max(s_, a) - a):.0f}"
            for s_, e, kind in jobs
            if e > a and s_ < b
        ]
        return " ".join(inside) or "-"

    def send(widget, kind, pos: QPoint, button, buttons) -> None:
        ev = QMouseEvent(
            kind, QPointF(pos), QPointF(widget.mapToGlobal(pos)), button, buttons, Qt.KeyboardModifier.NoModifier
        )
        QApplication.sendEvent(widget, ev)

    def run_drag(widget, path_fn, seconds: float) -> tuple[float, float]:
        """Press, move along path_fn(t in [0, 1]) at args.rate events/s, release; returns (start, release time)."""
        L, N = Qt.MouseButton.LeftButton, Qt.MouseButton.NoButton
        n_events = int(seconds * args.rate)
        state = {"i": 0, "done": False, "release": 0.0}
        send(widget, QEvent.Type.MouseButtonPress, path_fn(0.0), L, L)
        start = time.perf_counter()

        def tick() -> None:
            state["i"] += 1
            i = state["i"]
            if i < n_events:
                send(widget, QEvent.Type.MouseMove, path_fn(i / n_events), N, L)
            else:
                timer.stop()
                send(widget, QEvent.Type.MouseButtonRelease, path_fn(1.0), L, N)
                state["release"] = time.perf_counter()
                state["done"] = True

        timer = QTimer()
        timer.setTimerType(Qt.TimerType.PreciseTimer)
        timer.setInterval(int(round(1000.0 / args.rate)))
        timer.timeout.connect(tick)
        timer.start()
        wait_for(lambda: state["done"], seconds + 30)
        return start, state["release"]

    def final_latency(release: float) -> float:
        """ms from the release to the painted final frame of the state at release."""
        transfer, rotation = win.state.transfer, win.state.rotation

        def found():
            for t, f in painted:
                if (
                    t >= release
                    and f.quality == "final"
                    and f.transfer == transfer
                    and np.allclose(f.geometry.rotation, rotation, atol=1e-9)
                ):
                    return t
            return None

        wait_for(lambda: found() is not None, 30)
        t = found()
        return math.inf if t is None else 1e3 * (t - release)

    def fps(start: float, end: float) -> float:
        return sum(1 for t, _ in painted if start <= t <= end) / max(end - start, 1e-9)

    results: dict = {
        "volume": info.name,
        "shape": list(info.shape),
        "complex_spectra": info.n_spectra,
        "image_size": args.size,
        "soft": args.soft,
        "load_and_build_s": round(load_s, 1),
        "platform": QCoreApplication.instance().platformName(),
    }
    heartbeat.start()
    wait_for(lambda: False, 0.3)

    # ---- the drags: sweep the threshold handle back and forth; a circle of radius 150 px on the image
    slider = win.controls.threshold.slider
    lo, hi = info.value_range
    canvas = win.canvas
    c = canvas.rect().center()

    hand: dict[str, int] = {}

    def grab_handle() -> None:
        """Where the slider's handle is now: each slider drag starts on it (a press beside it would only
        page-step the slider, and the drag would move nothing)."""
        opt = QStyleOptionSlider()
        slider.initStyleOption(opt)
        rect = slider.style().subControlRect(
            QStyle.ComplexControl.CC_Slider, opt, QStyle.SubControl.SC_SliderHandle, slider
        )
        hand.update(x0=rect.center().x(), y0=rect.center().y())
        hand["span"] = int(0.6 * min(slider.width() - hand["x0"], slider.width()))  # to the right, inside

    def slider_path(t: float) -> QPoint:  # two round trips from the handle
        return QPoint(int(hand["x0"] + hand["span"] * 0.5 * (1 - math.cos(2 * math.pi * 2 * t))), hand["y0"])

    def circle(t: float) -> QPoint:
        a = 2 * math.pi * 1.5 * t
        return QPoint(int(c.x() + 150 * math.sin(a)), int(c.y() - 150 * (1 - math.cos(a)) * 0.5))

    def pane_circle(t: float) -> QPoint:  # the same turns, in the 3-D pane (radius a third of its size)
        w = nav.plotter
        r, a = min(w.width(), w.height()) / 3.0, 2 * math.pi * 1.5 * t
        return QPoint(int(w.width() / 2 + r * math.sin(a)), int(w.height() / 2 - r * (1 - math.cos(a)) * 0.5))

    def reset_instruments() -> None:
        gaps.clear()
        beat_times.clear()
        gap_cpu.clear()
        painted.clear()
        jobs.clear()
        nav.render_ms.clear()
        nav.render_cpu_ms.clear()

    def measure(name: str, kind: str) -> None:
        """One drag of ``kind`` ('slider' or 'rotation'), recorded under ``name``."""
        reset_instruments()
        if kind == "slider":
            grab_handle()
        widget, path = {
            "slider": (slider, slider_path),
            "rotation": (canvas, circle),
            "pane": (nav.plotter, pane_circle),
        }[kind]
        t0_, t1_ = run_drag(widget, path, args.seconds)
        remember_worst_gap(name)  # before the settling below, whose waits are the benchmark's own
        stall = max(gaps) * 1e3 if gaps else math.nan
        worst = worst_gaps()  # before the wait for the final frame below
        phases[name] = {
            "fps": round(fps(t0_, t1_), 1),
            "final_latency_ms": round(final_latency(t1_), 1),
            "stall_ms": round(stall, 1),
            "worst_gaps_ms": worst,
        }
        previews = [f for _, f in painted if f.quality == "preview"]
        if previews:
            phases[name]["preview_render_ms_median"] = round(
                float(np.median([f.timings["total_ms"] for f in previews])), 1
            )
        add_pane_renders(phases[name])
        wait_for(lambda: False, 0.3)

    def add_pane_renders(phase: dict) -> None:
        """The 3-D pane's frames during the phase: how many, and the GUI thread's time in each (ms)."""
        if args.navigator and nav.render_ms:
            ms = np.asarray(nav.render_ms)
            phase["pane_renders"] = len(ms)
            phase["pane_render_ms"] = [round(float(np.median(ms)), 1), round(float(ms.max()), 1)]
            cpu = np.asarray(nav.render_cpu_ms)
            phase["pane_render_cpu_ms"] = [round(float(np.median(cpu)), 1), round(float(cpu.max()), 1)]

    def settle() -> None:
        wait_for(lambda: win.service.idle and win.service.preparing is None, 120)
        default_cache().wait(120)  # a first build's cache entry is written in the background: let it finish
        wait_for(lambda: False, 0.2)

    def start_refinement(tau: float) -> bool:
        """A new threshold, let go: the viewer refines it after REFINE_MS; True once the refinement runs."""
        win.state.set_threshold(tau)
        return wait_for(lambda: win.service.refining, 10)

    phases: dict[str, dict] = {}
    results: dict = {
        "volume": info.name,
        "shape": list(info.shape),
        "complex_spectra": info.n_spectra,
        "image_size": args.size,
        "soft": args.soft,
        "load_and_build_s": round(load_s, 1),
        "platform": QCoreApplication.instance().platformName(),
        "phases": phases,
    }
    heartbeat.start()
    if args.soft > 0:  # the slider and the refinement keep it
        tf = win.state.transfer
        win.state.set_transfer(type(tf)(tf.mode, tf.lo, tf.hi, args.soft))
    win.state.set_threshold(lo + 0.2 * (hi - lo))
    settle()
    measure("slider (idle)", "slider")
    settle()
    measure("rotation (idle)", "rotation")
    if args.navigator:
        settle()
        measure("rotation in the 3-D pane", "pane")
        phases["rotation in the 3-D pane"]["surface_builds"] = nav.surface_builds
    for kind in ("slider", "rotation"):
        settle()
        ran = start_refinement(lo + (0.25 if kind == "slider" else 0.35) * (hi - lo))
        measure(f"{kind} while refining", kind)
        phases[f"{kind} while refining"]["refinement_was_running"] = ran
    if not args.no_rebuild:
        for kind in ("slider", "rotation"):
            settle()
            terms = win.controls.terms.value()
            win.controls.terms.setValue(terms - 1)  # one fewer each time: never a volume in the cache
            win.controls.rebuild.click()
            ran = wait_for(lambda: win.service.preparing is not None, 10)
            measure(f"{kind} while rebuilding", kind)
            phases[f"{kind} while rebuilding"]["rebuild_was_running"] = ran and win.service.preparing is not None
    settle()
    reset_instruments()
    out_dir = Path(tempfile.mkdtemp(prefix="fvr-bench-gui-"))
    atexit.register(shutil.rmtree, out_dir, True)
    done: list[str] = []
    win.service.turntable_finished.connect(done.append)
    win.service.turntable_failed.connect(done.append)
    t_start = time.perf_counter()
    win.exporter.export_turntable(str(out_dir / "turntable.gif"), n_frames=args.turntable_frames)
    wait_for(lambda: bool(done), 600)
    remember_worst_gap("turntable")
    phases["turntable"] = {
        "stall_ms": round(max(gaps) * 1e3 if gaps else math.nan, 1),
        "seconds": round(time.perf_counter() - t_start, 1),
        "result": str(done[0] if done else ""),
        "turntable_worst_gaps_ms": worst_gaps(),
    }
    add_pane_renders(phases["turntable"])
    heartbeat.stop()
    if args.navigator:
        results["pane_size_px"] = [nav.plotter.width(), nav.plotter.height()]
    win.close()

    idle_s, idle_r = phases["slider (idle)"], phases["rotation (idle)"]
    results["navigator"] = bool(args.navigator)
    results["stall_ms"] = max(ph["stall_ms"] for ph in phases.values())
    results["slider_fps"] = idle_s["fps"]
    results["rotation_fps"] = idle_r["fps"]
    results["slider_final_latency_ms"] = idle_s["final_latency_ms"]
    results["rotation_final_latency_ms"] = idle_r["final_latency_ms"]
    checks = {
        "stall_ms": results["stall_ms"] <= TARGETS["stall_ms"],
        "slider_fps": results["slider_fps"] >= TARGETS["slider_fps"],
        "rotation_fps": results["rotation_fps"] >= TARGETS["rotation_fps"],
        "final_latency_ms": max(results["slider_final_latency_ms"], results["rotation_final_latency_ms"])
        <= TARGETS["final_latency_ms"],
    }
    results["pass"] = checks
    size = "automatic" if args.size == 0 else f"{args.size}^2"
    print(
        f"bench_gui: {info.name} {info.shape[0]}x{info.shape[1]}x{info.shape[2]}, {info.n_spectra} spectra, "
        f"{size} final, built in {load_s:.1f} s ({results['platform']})"
    )
    print(
        f"  {'phase':26s} {'stall ms':>9s} {'fps':>6s} {'final ms':>9s}  worst gaps "
        "[wall ms, GUI-thread CPU ms, what ran in it: X-ray paints X, pane frames P, ms@ms into it]"
    )
    for name, ph in phases.items():
        fps_s = f"{ph['fps']:6.1f}" if "fps" in ph else f"{'-':>6s}"
        fin = f"{ph['final_latency_ms']:9.1f}" if "final_latency_ms" in ph else f"{'-':>9s}"
        done_as = f"({ph.get('seconds', '')} s, {Path(str(ph.get('result', ''))).name})"
        extra = ph.get("worst_gaps_ms") or f"{done_as} {ph.get('turntable_worst_gaps_ms', '')}"
        flags = (
            ""
            if ph.get("refinement_was_running", True) and ph.get("rebuild_was_running", True)
            else "  (the background work had ended before the drag)"
        )
        print(f"  {name:26s} {ph['stall_ms']:9.1f} {fps_s} {fin}  {extra}{flags}")
    if args.navigator:
        pw, ph_ = results["pane_size_px"]
        print(f"  3-D pane ({pw}x{ph_} px): {'frames':>14s} {'median ms':>9s} {'max ms':>7s}  GUI CPU med, max")
        for name, ph in phases.items():
            med, top = ph.get("pane_render_ms", (math.nan, math.nan))
            cmed, ctop = ph.get("pane_render_cpu_ms", (math.nan, math.nan))
            print(f"  {name:26s} {ph.get('pane_renders', 0):6d} {med:9.1f} {top:7.1f}   {cmed:6.1f} {ctop:6.1f}")
    rows = [
        ("GUI longest stall, every phase (ms)", results["stall_ms"], f"<= {TARGETS['stall_ms']:g}", checks["stall_ms"]),
        ("slider drag fps (idle)", results["slider_fps"], f">= {TARGETS['slider_fps']:g}", checks["slider_fps"]),
        (
            "rotation drag fps (idle)",
            results["rotation_fps"],
            f">= {TARGETS['rotation_fps']:g}",
            checks["rotation_fps"],
        ),
        (
            "final after slider (ms)",
            results["slider_final_latency_ms"],
            f"<= {TARGETS['final_latency_ms']:g}",
            results["slider_final_latency_ms"] <= TARGETS["final_latency_ms"],
        ),
        (
            "final after rotation (ms)",
            results["rotation_final_latency_ms"],
            f"<= {TARGETS['final_latency_ms']:g}",
            results["rotation_final_latency_ms"] <= TARGETS["final_latency_ms"],
        ),
    ]
    for name, value, target, ok in rows:
        print(f"  {name:36s} {value:8.1f}   target {target:8s} {'PASS' if ok else 'FAIL'}")
    gc.callbacks.remove(on_gc)
    sampling.set()
    from collections import Counter

    for gap, t0, t1, phase in worst_windows:  # name what the threads did in each phase's longest gap
        if samples and gap > TARGETS["stall_ms"] / 1e3:
            seen = Counter(st for t, st in samples if t0 <= t <= t1)
            print(f"  threads during the longest gap of {phase} ({1e3 * gap:.1f} ms), most sampled stacks:")
            for st, n in seen.most_common(6):
                print(f"    {n} x {st}")
    if gc_pauses:
        worst = max(gc_pauses)
        results["gc_collections"] = len(gc_pauses)
        results["gc_longest_ms"] = round(1e3 * worst[0], 1)
        print(
            f"  garbage collections during the run: {len(gc_pauses)}, longest {1e3 * worst[0]:.1f} ms "
            f"(generation {worst[1]}, {worst[2]} thread)"
        )
    try:
        load1 = os.getloadavg()[0]
        print(f"  load average {load1:.2f} on {os.cpu_count()} cores")
        results["load_average"] = round(load1, 2)
    except OSError:
        pass
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
