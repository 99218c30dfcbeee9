"""Screenshots of the viewer at a few thresholds, settled, at the default window size and zoomed in.

Opens the viewer's MainWindow (under Xvfb) on a volume with the default settings of a first start (a fresh
settings folder), and for each threshold waits until the frame is settled (final, refined when refinement is on,
readout steady), grabs the whole window and the canvas, zooms in with the canvas's own zoom (the wheel's path),
waits again and grabs again. Prints one line per shot with the accuracy readout, its colour and the info line,
and writes ``shots.json`` beside the PNGs. Uses only the viewer's public API, so it runs against older checkouts
too (issue 14's before/after pictures)::

    FVR_CACHE_DIR=/tmp/cache QT_QPA_PLATFORM=xcb xvfb-run -a -s "-screen 0 1600x1000x24" \\
        .venv/bin/python benchmarks/screenshots_issue14.py \\
        ../shared/data/visible_human_female_head_512x512x234_HU.nrrd \\
        --out shots --prefix after --tau 300 1500 2900 --zoom 4
"""

from __future__ import annotations

import argparse
import html
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def _parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("volume", help="the file to open")
    p.add_argument("--out", required=True, help="folder for the PNGs and shots.json")
    p.add_argument("--prefix", default="shot", help="file names: PREFIX_TAU_zoom1.png, ...")
    p.add_argument("--tau", type=float, nargs="+", default=[300.0, 1500.0, 2900.0])
    p.add_argument("--zoom", type=float, default=4.0, help="zoom factor of the second shot of each threshold")
    p.add_argument(
        "--anchor",
        choices=("centre", "peak"),
        default="centre",
        help="the point the zoom keeps fixed: the canvas centre (the default) or the image's brightest pixel",
    )
    p.add_argument("--timeout", type=float, default=600.0, help="seconds to wait for one settled frame")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    # a first start: no remembered window, resolution, ringing choice or transfer function
    os.environ["XDG_CONFIG_HOME"] = tempfile.mkdtemp(prefix="fvr-shots-config-")

    import numpy as np
    from PySide6.QtCore import QPointF, QSettings
    from PySide6.QtWidgets import QApplication

    import app as app_package
    from app.main_window import MainWindow

    print(f"viewer from {Path(app_package.__file__).parent}", flush=True)

    app = QApplication.instance() or QApplication([sys.argv[0]])
    app.setOrganizationName("fvr-shots")
    app.setApplicationName("fvr-shots")
    QSettings().clear()
    win = MainWindow()
    win.show()

    def pump(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            app.processEvents()
            time.sleep(0.01)

    def readout() -> tuple[str, str]:
        text = win.controls.error_label.text()
        m = re.search(r"color:\s*(#[0-9a-fA-F]+|\w+)", text)
        plain = html.unescape(re.sub(r"<[^>]+>", "", text))
        return plain, (m.group(1) if m else "none")

    zooming = {"on": False}
    win.canvas.zoom_finished.connect(lambda: zooming.update(on=False))

    def settled() -> bool:
        sch = win.scheduler
        frame = sch.frame
        if frame is None or not sch.is_settled():
            return False
        if zooming["on"]:  # the zoom animation still runs
            return False
        return not sch.refine_enabled or win.service.is_refined(frame)

    def wait_settled(what: str) -> float:
        """Wait until the frame is settled and it, the readout and the info line stayed so for 1.5 s."""
        t0 = time.monotonic()
        steady_since: float | None = None
        last: Any = None
        while True:
            app.processEvents()
            time.sleep(0.02)
            now = time.monotonic()
            if now - t0 > args.timeout:
                raise SystemExit(f"screenshots: {what} did not settle in {args.timeout:g} s")
            if not settled():
                steady_since, last = None, None
                continue
            state = (id(win.scheduler.frame), readout(), win.panels.info_line())
            if state != last:
                steady_since, last = now, state
            elif steady_since is not None and now - steady_since >= 1.5:
                return now - t0

    def anchor_point() -> QPointF | None:
        """Where the zoom is anchored (widget coordinates): None for the centre, else the brightest pixel."""
        if args.anchor == "centre":
            return None
        frame = win.scheduler.frame
        assert frame is not None  # settled
        image = np.asarray(frame.image)
        row, col = np.unravel_index(int(np.argmax(image)), image.shape)
        rect = win.canvas.image_rect()
        x = rect.left() + (col + 0.5) / image.shape[1] * rect.width()
        y = rect.top() + (row + 0.5) / image.shape[0] * rect.height()
        return QPointF(float(x), float(y))

    suffix = "" if args.anchor == "centre" else f"_{args.anchor}"
    records = []
    win.opener.open_path(args.volume)
    waited = wait_settled("the first frame")
    print(f"opened {args.volume} in {waited:.1f} s; window {win.width()}x{win.height()}", flush=True)
    for tau in args.tau:
        anchor: QPointF | None = None
        for zoom_step in (1.0, args.zoom):
            tag = "zoom1" if zoom_step == 1.0 else f"zoom{args.zoom:g}"
            if zoom_step == 1.0:
                win.state.set_threshold(tau)
            else:
                anchor = anchor_point()
                zooming["on"] = True
                win.canvas.zoom_by(zoom_step, anchor)  # the wheel's path: animated
            waited = wait_settled(f"tau {tau:g} {tag}")
            frame = win.scheduler.frame
            assert frame is not None  # settled
            name = f"{args.prefix}_{tau:g}_{tag}" + (suffix if zoom_step != 1.0 else "")
            win.screenshot().save(str(out / f"{name}.png"))
            win.canvas.grab_image().save(str(out / f"{name}_canvas.png"))
            text, colour = readout()
            disp = win.state.display
            rec = {
                "name": name,
                "tau": tau,
                "zoom": round(float(win.canvas.zoom), 3),
                "waited_s": round(waited, 1),
                "readout": text,
                "readout_colour": colour,
                "bound": win.controls.bound_label.text(),
                "info_line": win.panels.info_line(),
                "image_shape": list(frame.image.shape),
                "pixel_size_mm": round(float(frame.geometry.pixel_size), 4),
                "refined": bool(win.service.is_refined(frame)),
                "antialiased": bool(getattr(frame, "antialiased", False)),
                "image_min": float(frame.image.min()),
                "image_max": float(frame.image.max()),
                "window_level": float(disp.level),
                "window_width": float(disp.width),
                "window": [win.width(), win.height()],
                "canvas": [win.canvas.width(), win.canvas.height()],
            }
            records.append(rec)
            print(
                f"{name}: {text} [{colour}] · {rec['info_line']} · {rec['image_shape'][0]}^2 px of "
                f"{rec['pixel_size_mm']} mm, image {rec['image_min']:.3g}..{rec['image_max']:.3g}, "
                f"zoom {rec['zoom']}, settled in {waited:.1f} s",
                flush=True,
            )
        zooming["on"] = True
        win.canvas.zoom_by(1.0 / args.zoom, anchor)  # back to the opening framing for the next threshold
        wait_settled(f"tau {tau:g} zoom back")
    (out / f"{args.prefix}{suffix}_shots.json").write_text(json.dumps(records, indent=1))
    win.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
