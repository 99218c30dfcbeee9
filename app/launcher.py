"""The ``fvr`` command: ``fvr render ...`` runs the headless renderer, anything else opens the viewer.

``fvr``                       the viewer on the built-in head phantom
``fvr FILE``                  the viewer on a file (or a DICOM folder)
``fvr FILE --spacing 1 1 2``  ... with the voxel size in mm along i, j, k (for .npy/.npz, or a wrong header)
``fvr FILE --tau 300 --view left --screenshot OUT.png --quit``
                              open, render at final quality, save a screenshot of the whole window, exit
``fvr FILE --class 300::bone --class -100:150:skin --depth-cue 0.5 --shade 45 --screenshot OUT.png --quit``
                              ... with colour classes, depth cue and shading (the options of ``fvr render``)

Bad arguments end with one line on stderr and exit status 2. Qt is imported only on the viewer's path.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

__all__ = ["main", "build_parser", "parse_args"]

VIEWS = ("anterior", "posterior", "left", "right", "superior", "inferior")


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        from fvr_core.cli import NEGATIVE_ARGUMENT

        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_ARGUMENT  # "--class -100:150:skin", "--tau -1e3" are values

    def error(self, message: str) -> None:  # one line, exit 2
        self.exit(2, f"fvr: error: {message} (see fvr --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from fvr_core.cli import add_basis_options, add_effects_options, add_transfer_options

    p = _Parser(
        prog="fvr",
        description="Fourier volume rendering viewer: X-ray-like projections of CT/MR "
        "volumes with an interactive threshold. 'fvr render --help' for the headless renderer.",
    )
    p.add_argument("file", nargs="?", help="volume file or DICOM folder (default: the built-in head phantom)")
    add_transfer_options(p, soft_default=None)  # the same options as fvr render's; no --soft: the last used
    add_basis_options(p)
    add_effects_options(p)  # fvr render's --class, --class-preset, --depth-cue, --shade, --relief
    b = p.add_argument_group("display")
    b.add_argument(
        "--size",
        type=int,
        metavar="PIXELS",
        help="final image size; 0: automatic, the data's resolution up to the screen's "
        "(default: the last used; automatic at first, 256 with --screenshot/--quit)",
    )
    b.add_argument("--no-refine", action="store_true", help="do not make settled images exact")
    b.add_argument("--antialias", action="store_true", help="suppress ringing at sharp edges (a little softer)")
    g = p.add_argument_group("voxel spacing")
    g.add_argument(
        "--spacing",
        nargs=3,
        type=float,
        metavar=("SI", "SJ", "SK"),
        help="voxel size in mm along the file's i, j, k axes, replacing the file's own (needed for "
        ".npy/.npz, which store none: 1 mm is assumed, with a warning)",
    )
    v = p.add_argument_group("view and output")
    v.add_argument("--view", choices=VIEWS, help="patient view (default anterior)")
    v.add_argument(
        "--screenshot",
        metavar="OUT.png",
        help="save a screenshot of the whole window once the final frame is shown (replaces OUT.png)",
    )
    v.add_argument("--quit", action="store_true", help="exit after the final frame (and the screenshot)")
    return p


def parse_args(argv: list[str]) -> argparse.Namespace:
    """Parse and check the viewer's arguments; exits with status 2 and one line on a bad argument."""
    from fvr_core.cli import UsageError, check_effects_options, check_model_options

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_model_options(args)
        args.colour_classes = check_effects_options(args)
    except UsageError as exc:
        parser.error(str(exc))
    if args.size is not None and args.size != 0 and not 32 <= args.size <= 2048:
        parser.error(f"--size must be 32..2048 pixels, or 0 for automatic, got {args.size}")
    if args.file is not None and not os.path.exists(args.file):
        parser.error(f"{args.file} does not exist")
    if args.spacing is not None:
        from fvr_core.cli import spacing_option

        if args.file is None:
            parser.error("--spacing needs a FILE (the built-in phantom has its own spacing)")
        try:
            args.spacing = spacing_option("--spacing", args.spacing)
        except ValueError as exc:
            parser.error(str(exc))
    if args.screenshot is not None:
        folder = os.path.dirname(os.path.abspath(args.screenshot))
        if not os.path.isdir(folder):
            parser.error(f"the folder of --screenshot, {folder}, does not exist")
        if os.path.splitext(args.screenshot)[1].lower() not in (".png", ".jpg", ".jpeg", ".bmp"):
            parser.error("--screenshot must end in .png (or .jpg, .bmp)")
    return args


#: what a library import raises when the process cannot map it (``ulimit -v``): OpenSSL's hashlib, loaded by numba,
#: fails with MemoryError and then SystemError
_STARTUP_ERRORS = (ImportError, OSError, MemoryError, SystemError)


def _quiet_startup_logging() -> None:
    """No log record reaches stderr through logging's last-resort handler while the libraries load: hashlib
    logs a traceback for every hash it cannot load under a tight ``ulimit -v``, before the one-line error."""
    import logging

    root = logging.getLogger()
    if not root.handlers:
        root.addHandler(logging.NullHandler())


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``fvr``; ``argv`` excludes the program name."""
    argv = sys.argv[1:] if argv is None else list(argv)
    _quiet_startup_logging()
    if argv and argv[0] == "render":
        try:
            from fvr_core.cli import main as render_main
        except _STARTUP_ERRORS as exc:
            return _startup_failed(exc)
        return int(render_main(argv[1:]) or 0)
    try:
        import fvr_core.cli  # noqa: F401 - the options are fvr render's
    except _STARTUP_ERRORS as exc:
        return _startup_failed(exc)
    args = parse_args(argv)
    return _run_viewer(args)


def _startup_failed(exc: BaseException) -> int:
    """One line and exit status 2 when the libraries cannot be loaded (for example under ``ulimit -v``: numba,
    FFTW and Qt map far more address space than they use), instead of a screen of traceback."""
    import resource

    detail = (str(exc).splitlines() or [type(exc).__name__])[0].split(". ")[0][:200]
    try:
        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
    except (ValueError, OSError):
        soft = resource.RLIM_INFINITY
    if soft not in (resource.RLIM_INFINITY, -1):
        print(
            f"fvr: error: could not load the program's libraries within the address-space limit of "
            f"{soft / 2**20:.0f} MiB (ulimit -v): they need at least 1 GiB of address space, and rendering a "
            f"clinical CT several GiB; raise the limit ({type(exc).__name__}: {detail})",
            file=sys.stderr,
        )
    else:
        print(
            f"fvr: error: could not load the program's libraries ({type(exc).__name__}: {detail}); reinstall "
            "the package (see the README)",
            file=sys.stderr,
        )
    return 2


def effects_of(args: argparse.Namespace, pixel_size: float):
    """The :class:`~fvr_core.effects.Effects` the command line asks for, as ``fvr render`` means them, at an
    image of ``pixel_size`` mm (``--relief`` is in mm, the viewer's relief in pixel sizes; without it, 2 pixel
    sizes, as ``fvr render``); None when it asks for none. ``ValueError`` (one line) for a relief the viewer
    cannot show."""
    from fvr_core.effects import Effects

    classes = getattr(args, "colour_classes", None)
    if classes is None and args.depth_cue is None and args.shade is None:
        return None
    relief_px, light = 0.0, Effects.light_deg
    if args.shade is not None:
        light = float(args.shade)
        relief_px = 2.0 if args.relief is None else float(args.relief) / pixel_size
        if not 0.0 <= relief_px <= 50.0:
            raise ValueError(
                f"--relief {args.relief:g} mm is {relief_px:.3g} pixel sizes of this image ({pixel_size:.3g} mm): "
                "the viewer shows 0 to 50; give a smaller --relief or a larger --size"
            )
    return Effects(tuple(classes or ()), float(args.depth_cue or 0.0), relief_px, light)


def _run_viewer(args: argparse.Namespace) -> int:
    try:
        from PySide6.QtCore import QTimer
        from PySide6.QtWidgets import QApplication

        from fvr_core import named_view

        from .dialogs import install_excepthook
        from .main_window import MainWindow
    except _STARTUP_ERRORS as exc:
        return _startup_failed(exc)

    app = QApplication.instance() or QApplication([sys.argv[0]])
    app.setOrganizationName("fvr")
    app.setApplicationName("FVR viewer")
    scripted = bool(args.screenshot or args.quit)
    status = {"code": 0, "done": False}
    if scripted:

        def batch_hook(etype, value, tb) -> None:  # one line and exit status 2, no traceback
            if issubclass(etype, KeyboardInterrupt):
                print("fvr: interrupted", file=sys.stderr)
                status["code"], status["done"] = 130, True
                app.exit(130)
                return
            print(f"fvr: error: {str(value) or etype.__name__}", file=sys.stderr)
            status["code"], status["done"] = 2, True
            app.exit(2)

        sys.excepthook = batch_hook
    else:
        install_excepthook()
    window = MainWindow(scripted=scripted)
    window.controls.terms.setValue(args.terms)
    window.controls.basis.setCurrentIndex(max(0, window.controls.basis.findData(args.basis)))
    if args.size is not None:
        window.scheduler.image_size = args.size
    if args.no_refine:
        window.scheduler.refine_enabled = False
        window.act_refine.setChecked(False)
    if args.antialias:
        window.scheduler.antialias = True
        window.act_antialias.setChecked(True)
    if args.window is not None:
        window.installer.set_pending_state(
            mode="window",
            lo=args.window[0],
            hi=args.window[1],
            soft=args.soft,
            rotation=named_view(args.view) if args.view else None,
        )
    else:
        window.installer.set_pending_state(
            mode="below" if args.below else ("above" if args.tau is not None else None),
            lo=args.tau,
            soft=args.soft,
            rotation=named_view(args.view) if args.view else None,
        )
    if getattr(args, "colour_classes", None) is not None or args.depth_cue is not None or args.shade is not None:

        def apply_effects(info) -> None:  # the first volume: the image size and pixel size are known now
            if getattr(apply_effects, "done", False):
                return
            apply_effects.done = True  # type: ignore[attr-defined]
            try:
                effects = effects_of(args, info.field_of_view / window.scheduler.render_size())
            except ValueError as exc:  # batch: one line and exit status 2 (no frame yet); else a message
                window.show_error("Colour, depth and shading", str(exc))
                return
            window.effects.model.restore(effects, args.class_preset)

        window.volume_loaded.connect(apply_effects)
    window.show()

    if scripted:

        def finish(code: int) -> None:
            if not status["done"]:
                status["done"] = True
                status["code"] = code
                window.close()
                app.quit()

        def on_settled(_frame: object) -> None:
            if status["done"] or getattr(on_settled, "armed", False):
                return
            on_settled.armed = True  # type: ignore[attr-defined]
            QTimer.singleShot(400, save)  # let the histogram and the error estimate catch up

        def save() -> None:
            if args.screenshot:
                app.processEvents()
                if not window.screenshot().save(args.screenshot):
                    print(f"fvr: error: could not write {args.screenshot}", file=sys.stderr)
                    finish(2)
                    return
                print(f"{args.screenshot}: {window.panels.info_line()}")
            if args.quit:
                finish(0)

        def on_error(message: str) -> None:
            if window.scheduler.frame is None:
                print(f"fvr: error: {message}", file=sys.stderr)
                finish(2)  # a bad file, as fvr render: one line, exit status 2

        def on_refine_failed(message: str) -> None:  # the image is shown, unrefined
            print(f"fvr: error: {message}", file=sys.stderr)

        def on_warning(message: str) -> None:
            for line in message.splitlines():
                print(f"fvr: warning: {line}", file=sys.stderr)

        window.view_settled.connect(on_settled)
        window.error_shown.connect(on_error)
        window.scheduler.refine_failed.connect(on_refine_failed)
        window.warning_shown.connect(on_warning)
        window.service.prepare_cancelled.connect(lambda: finish(1))

        def on_interrupt(*_args: object) -> None:  # Ctrl-C: as fvr render, one line and exit status 130
            if not status["done"]:
                print("fvr: interrupted", file=sys.stderr)
                finish(130)

        signal.signal(signal.SIGINT, on_interrupt)
        tick = QTimer(window)  # Python runs signal handlers only between its own bytecodes: visit it often
        tick.timeout.connect(lambda: None)
        tick.start(200)
        QTimer.singleShot(15 * 60 * 1000, lambda: (print("fvr: error: timed out", file=sys.stderr), finish(1)))

    given = {} if args.spacing is None else {"spacing": args.spacing}  # OpenController.open_path(spacing=...)
    opener = window.opener
    QTimer.singleShot(0, lambda: opener.open_path(args.file, **given) if args.file else opener.open_phantom())
    code = app.exec()
    if window.isVisible():
        window.close()  # stops the worker threads before the interpreter exits
    return status["code"] if scripted else int(code)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
