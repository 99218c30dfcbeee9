"""`fvr render`: the headless renderer (no Qt). Bad arguments and bad files end with one line and exit status 2."""

from __future__ import annotations

import argparse
import dataclasses
import errno
import math
import os
import re
import sys
import time
import warnings
from pathlib import Path
from typing import NoReturn

import numpy as np

from ._memory import out_of_memory_message
from ._text import one_line_warnings
from .antialias import suppress_ringing
from .cache import default_cache
from .classes import MAX_CLASSES, ClassView, ColourClass, compose, load_presets, parse_class
from .crop import box_from_mm, crop_record, crop_volume, find_table
from .depth import check_strength, depth_cued_frame, depth_range, ramp
from .dicom_out import DICOM_SUFFIXES, publish_dicom, series_description
from .display import (
    IMAGE_SUFFIXES,
    OutputExistsError,
    check_targets,
    json_number,
    publish_colour_image,
    publish_image,
)
from .renderer import DEFAULT_IMAGE_SIZE, FourierRenderer, Frame, NotEnoughMemoryError, PreprocessCancelled, View
from .shading import shade
from .transfer import TransferFunction, default_threshold
from .views import NAMED_VIEWS, check_rotation, named_view, view_from_angles
from .volume import RAW_ORIENTATIONS, orientation_known

__all__ = ["main", "build_parser", "check_effects_options", "add_effects_options", "sidecar", "spacing_option"]


#: what argparse must take for a value, not an option: "-1e3", "-inf" and class specs that start with a number
#: ("--class -100:150:skin"); ``fvr render``'s and the viewer's parsers set it as ``_negative_number_matcher``
NEGATIVE_ARGUMENT = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(:.*)?$|^-inf(inity)?$", re.I)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        # argparse takes "-1e3" and "-inf" for options ("expected one argument"); numbers they are
        # and so are class specs that start with one ("--class -100:150:skin")
        self._negative_number_matcher = NEGATIVE_ARGUMENT

    def error(self, message: str) -> NoReturn:  # one line, exit 2
        self.exit(2, f"fvr render: error: {message} (see fvr render --help)\n")


class UsageError(ValueError):
    """A bad command-line combination."""


def add_transfer_options(parser: argparse.ArgumentParser, soft_default: float | None = 0.0) -> None:
    """The transfer-function options of ``fvr render`` and the viewer (checked by :func:`check_model_options`)."""
    tf = parser.add_argument_group("transfer function (values in the data's units, HU for CT)")
    tf.add_argument(
        "--tau", type=float, help="threshold: keep values >= TAU (default: 300 HU for CT, else Otsu's threshold)"
    )
    tf.add_argument("--below", action="store_true", help="keep values below TAU instead")
    tf.add_argument("--window", nargs=2, type=float, metavar=("LO", "HI"), help="keep LO <= value <= HI")
    tf.add_argument(
        "--soft", type=float, default=soft_default, metavar="WIDTH", help="edge width (soft threshold), data units"
    )


def add_basis_options(parser: argparse.ArgumentParser) -> None:
    """The value-basis options of ``fvr render`` and the viewer."""
    b = parser.add_argument_group("basis")
    b.add_argument(
        "--terms",
        type=int,
        default=8,
        metavar="T",
        help="t: the volume is expanded over T+1 complex spectra (Fourier terms 0..T); default 8",
    )
    b.add_argument(
        "--basis", choices=("svd", "fourier"), default="svd", help="value basis (default svd: measured best)"
    )


def add_effects_options(parser: argparse.ArgumentParser) -> None:
    """The shading, colour-class and depth-cue options of ``fvr render`` and the viewer (checked by
    :func:`check_effects_options`)."""
    sh = parser.add_argument_group("directional shading (fvr_core.shading)")
    sh.add_argument(
        "--shade",
        type=float,
        metavar="DEG",
        help="add the projection of the gradient along a light direction in the image plane, DEG from "
        "the image's right towards its down (0: right, 90: down, -90: up)",
    )
    sh.add_argument(
        "--relief",
        type=float,
        default=None,
        metavar="MM",
        help="with --shade: the image + MM x its derivative towards the light (default 2 pixel sizes)",
    )
    c = parser.add_argument_group("colour classes (fvr_core.classes) and depth cueing (fvr_core.depth)")
    c.add_argument(
        "--class",
        dest="classes",
        action="append",
        metavar="LO:HI:COLOUR[:WEIGHT]",
        help=f"a colour class (repeat for up to {MAX_CLASSES}): keep LO <= value <= HI (LO empty: below HI; HI "
        "empty: at or above LO), coloured COLOUR (a name such as white, bone, red, skin, cyan, or #rrggbb), "
        "weighted WEIGHT (default 1); the classes add up to an RGB image (.png RGB, .tif 16-bit RGB, .npy one "
        "plane per class)",
    )
    c.add_argument("--class-soft", type=float, default=0.0, metavar="WIDTH", help="edge width of the --class windows")
    c.add_argument(
        "--class-preset",
        metavar="NAME",
        help="colour classes from resources/class_presets.json (CT in HU: bone-soft-vessels, bone, lung, ct-four)",
    )
    c.add_argument(
        "--depth-cue",
        type=float,
        metavar="STRENGTH",
        help="weight the line integrals by a ramp along the view: 1 at the nearest point of the object, "
        "1 - STRENGTH at the farthest (0..1): near parts bright, far parts dim",
    )


def check_model_options(args: argparse.Namespace) -> None:
    """Raise :class:`UsageError` (one line) for a bad transfer-function or basis option, before any work."""
    if args.window is not None and (args.tau is not None or args.below):
        raise UsageError("--window cannot be combined with --tau or --below")
    if not 0 <= args.terms <= 63:
        raise UsageError(f"--terms must be 0..63, got {args.terms}")
    if args.window is not None and not args.window[0] <= args.window[1]:
        raise UsageError(
            f"--window LO HI needs LO <= HI, got {args.window[0]:g} {args.window[1]:g} (the edges are "
            "reversed: swap them)"
        )
    soft = 0.0 if args.soft is None else args.soft
    try:  # the transfer function's own checks (finite values, edge order, edge width), with stand-ins
        if args.window is not None:
            TransferFunction("window", args.window[0], args.window[1], soft)
        else:
            TransferFunction("below" if args.below else "above", 0.0 if args.tau is None else args.tau, None, soft)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fvr render", description="Render an X-ray-like Fourier volume rendering of a volume.")
    p.add_argument("volume", help="volume file or DICOM folder (NRRD, NIfTI, MetaImage, DICOM, raw, .npy/.npz)")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        help="output image: .png (8-bit), .tif/.tiff (16-bit), .npy (float32), .dcm (DICOM Secondary "
        "Capture, 16-bit, in the source's study when the volume is DICOM)",
    )
    p.add_argument(
        "--patient-name",
        metavar="NAME",
        default="",
        help=".dcm from a non-DICOM volume: the patient's name (default: an anonymous export)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace OUT and OUT.json if they exist")
    add_transfer_options(p)
    p.add_argument(
        "--floor",
        type=float,
        help="value mapped to zero weight (default -1024 for CT in HU, or the data minimum if lower; else the minimum)",
    )
    add_basis_options(p)
    v = p.add_argument_group("view (patient directions)")
    v.add_argument("--view", choices=tuple(NAMED_VIEWS), help="named view (default anterior)")
    v.add_argument("--azimuth", type=float, metavar="DEG", help="turn from anterior towards the patient's left")
    v.add_argument("--elevation", type=float, default=None, metavar="DEG", help="tilt the camera towards superior")
    v.add_argument(
        "--rotation",
        nargs=9,
        type=float,
        metavar="R",
        help="3x3 matrix row by row; columns: world directions of image right, down and the view direction",
    )
    v.add_argument("--quality", choices=("preview", "final"), default="final")
    v.add_argument(
        "--size",
        type=int,
        default=None,
        metavar="PIXELS",
        help="final image size (square, over the volume's diagonal); default: the data's resolution (pixels of "
        "the finest in-plane voxel spacing) over the view's projected extent of the volume",
    )
    v.add_argument(
        "--pixel-size",
        type=float,
        default=None,
        metavar="MM",
        help="pixel size in mm over the view's projected extent (default the finest in-plane voxel spacing)",
    )
    v.add_argument(
        "--antialias",
        action="store_true",
        help="suppress ringing at edges sharper than a pixel (a little softer image; fvr_core.antialias)",
    )
    add_effects_options(p)
    s = p.add_argument_group("which part of the file")
    s.add_argument("--series", metavar="UID", help="the DICOM series to open when a folder or DICOMDIR holds several")
    s.add_argument(
        "--crop",
        nargs=6,
        type=int,
        metavar=("I0", "I1", "J0", "J1", "K0", "K1"),
        help="keep voxels I0 <= i < I1, J0 <= j < J1, K0 <= k < K1 (index ranges of the file)",
    )
    s.add_argument(
        "--crop-mm",
        nargs=6,
        type=float,
        metavar=("X0", "X1", "Y0", "Y1", "Z0", "Z1"),
        help="keep the voxels whose centres lie in this world box (patient LPS, mm: +x left, +y posterior, "
        "+z superior); recorded in the sidecar's volume.crop",
    )
    s.add_argument(
        "--remove-table",
        action="store_true",
        help="find the patient table behind the body (fvr_core.crop.find_table) and crop it away; after --crop-mm",
    )
    s.add_argument("--downsample", type=int, default=1, metavar="N", help="keep every N-th voxel along each axis")
    g = p.add_argument_group("voxel spacing")
    g.add_argument(
        "--spacing",
        nargs=3,
        type=float,
        metavar=("SI", "SJ", "SK"),
        help="voxel size in mm along the file's i, j, k axes, replacing the file's own (needed for "
        ".npy/.npz, which store none: 1 mm is assumed, with a warning); before --downsample, which "
        "multiplies it; direction and origin stay the file's",
    )
    r = p.add_argument_group("headerless raw files")
    r.add_argument("--raw-shape", nargs=3, type=int, metavar=("X", "Y", "Z"))
    r.add_argument("--raw-dtype", choices=("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64"))
    r.add_argument("--raw-endian", choices=("little", "big"), default="little")
    r.add_argument(
        "--raw-spacing",
        nargs=3,
        type=float,
        metavar=("SX", "SY", "SZ"),
        help="voxel size in mm (default 1 1 1); or give --spacing, not both",
    )
    r.add_argument("--raw-offset", type=int, default=0, metavar="BYTES")
    r.add_argument(
        "--raw-orientation",
        type=str.upper,
        choices=("UNKNOWN", *RAW_ORIENTATIONS),
        default="UNKNOWN",
        metavar="CODE",
        help="where the axes i, j, k point in the patient, as in the viewer's raw dialog: LPS (axial slices, the "
        "first one inferior), LPI (the first one superior), with R for i running towards the patient's right "
        "and A for j towards the front; default unknown (the views are along the axes, not patient directions)",
    )
    return p


def _rotation(args: argparse.Namespace) -> np.ndarray:
    chosen = [
        n
        for n, on in (
            ("--view", args.view is not None),
            ("--rotation", args.rotation is not None),
            ("--azimuth/--elevation", args.azimuth is not None or args.elevation is not None),
        )
        if on
    ]
    if len(chosen) > 1:
        raise UsageError(f"give only one of {', '.join(chosen)}")
    if args.rotation is not None:
        # typed to 3 decimals (0.707) a rotation is off by ~1e-3; it is re-orthonormalised anyway
        return check_rotation(np.asarray(args.rotation, dtype=float).reshape(3, 3), atol=3e-3)
    if args.azimuth is not None or args.elevation is not None:
        return view_from_angles(args.azimuth or 0.0, args.elevation or 0.0)
    return named_view(args.view or "anterior")


def _transfer(args: argparse.Namespace, renderer: FourierRenderer | None = None) -> TransferFunction | None:
    """The transfer function the options ask for; without --tau or --window the volume's default threshold
    (from ``renderer``'s histogram; None while there is no renderer yet: the options are only checked)."""
    check_model_options(args)
    if args.window is not None:
        return TransferFunction("window", args.window[0], args.window[1], args.soft)
    tau = args.tau
    if tau is None:
        if renderer is None:  # only checking
            return None
        tau = default_threshold(renderer.grid.values, renderer.hist, renderer.floor, renderer.volume.units)
    return TransferFunction("below" if args.below else "above", tau, None, args.soft)


def spacing_option(option: str, values: list[float]) -> tuple[float, float, float]:
    """The voxel size given by ``option`` (``--spacing``, ``--raw-spacing``), checked as the loader checks it.

    Raises :class:`UsageError` (one line naming the option) when it is not three positive voxel sizes in mm
    within the range a volume accepts. Also used by the viewer's command line (``app.launcher``).
    """
    from .io._common import parse_spacing  # the loader's own check (the loader is imported only when needed)

    try:
        return parse_spacing(values)
    except (TypeError, ValueError) as exc:
        given = " ".join(f"{x:g}" if isinstance(x, (int, float)) else str(x) for x in values)
        raise UsageError(f"{option} must be three positive voxel sizes in mm, got {given} ({exc})") from None


def _load(args: argparse.Namespace):
    from . import io as fio  # the loader package

    if args.spacing is not None and args.raw_spacing is not None:
        raise UsageError("give the voxel size once: --spacing or --raw-spacing, not both")
    spacing = None if args.spacing is None else spacing_option("--spacing", args.spacing)
    raw = None
    if args.raw_shape is not None or args.raw_dtype is not None:
        if args.raw_shape is None or args.raw_dtype is None:
            raise UsageError("a raw file needs both --raw-shape and --raw-dtype")
        if min(args.raw_shape) < 1:
            raise UsageError(
                f"--raw-shape must be three positive voxel counts, got {' '.join(map(str, args.raw_shape))}"
            )
        raw_spacing = (1.0, 1.0, 1.0)
        if args.raw_spacing is not None:
            raw_spacing = spacing_option("--raw-spacing", args.raw_spacing)

        if args.raw_offset < 0:
            raise UsageError(f"--raw-offset must be 0 or more bytes, got {args.raw_offset}")
        orientation = None if args.raw_orientation == "UNKNOWN" else args.raw_orientation
        raw = fio.RawParams(
            tuple(args.raw_shape), args.raw_dtype, args.raw_endian, raw_spacing, args.raw_offset, orientation
        )
    elif args.raw_orientation != "UNKNOWN":
        raise UsageError(
            "--raw-orientation is for headerless raw files (with --raw-shape and --raw-dtype); other formats "
            "store their orientation"
        )
    elif args.raw_spacing is not None:
        raise UsageError(
            "--raw-spacing is for headerless raw files (with --raw-shape and --raw-dtype); use "
            "--spacing to give the voxel size of any other file"
        )
    crop = None
    if args.crop is not None:
        c = args.crop
        if any(c[2 * a] < 0 or c[2 * a + 1] <= c[2 * a] for a in range(3)):
            raise UsageError(f"--crop needs 0 <= I0 < I1, 0 <= J0 < J1, 0 <= K0 < K1, got {' '.join(map(str, c))}")
        crop = ((c[0], c[1]), (c[2], c[3]), (c[4], c[5]))
    if args.downsample < 1:
        raise UsageError(f"--downsample must be 1 or more, got {args.downsample}")
    with warnings.catch_warnings(record=True) as caught:  # printed as one line each, not with source lines
        warnings.simplefilter("always", fio.VolumeLoadWarning)
        volume = fio.load_volume(
            args.volume, raw=raw, series_uid=args.series, crop=crop, downsample=args.downsample, spacing=spacing
        )
    fmt = str(volume.meta.get("format", "")) if isinstance(volume.meta, dict) else ""
    if args.series is not None and not fmt.startswith("DICOM"):
        raise UsageError(
            f"--series chooses a DICOM series, but {Path(args.volume).name} is {fmt or 'not DICOM'} "
            "and holds one volume; drop --series"
        )
    for w in caught:  # one line each (run() shows every other warning that way too)
        warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    if raw is not None and args.raw_spacing is None and spacing is None:  # raw data store no voxel size
        print(
            "fvr render: warning: no --raw-spacing: 1 mm isotropic voxel spacing was assumed for the raw data; "
            "give the real one with --raw-spacing SX SY SZ",
            file=sys.stderr,
        )
    if args.crop is not None and args.crop_mm is not None:
        raise UsageError("give the crop once: --crop (voxel indices) or --crop-mm (world mm), not both")
    if args.crop_mm is not None:
        try:
            volume = crop_volume(volume, box_from_mm(volume, np.reshape(args.crop_mm, (3, 2))))
        except ValueError as exc:
            raise UsageError(f"--crop-mm: {exc}") from None
    if args.remove_table:
        table = find_table(volume)
        if table is None:
            print(
                f"fvr render: warning: --remove-table found no table behind the body in {volume.name}; "
                "nothing was cropped",
                file=sys.stderr,
            )
        else:
            volume = crop_volume(volume, table.box)
    return volume


def sidecar(frame: Frame, renderer: FourierRenderer, volume, errors: dict, timings: dict, encoding: dict) -> dict:
    """The JSON record written beside every output image."""
    return {
        "volume": {
            "name": volume.name,
            "shape": list(volume.shape),
            "spacing_mm": list(volume.spacing),
            "units": volume.units,
            "modality": volume.modality,
            "orientation_known": orientation_known(volume),
            "crop": crop_record(volume),
        },
        "geometry": frame.geometry.to_dict(),
        "value_floor": renderer.floor,
        "transfer_function": frame.transfer.to_dict(),
        "basis": renderer.basis.name,
        "t": renderer.basis.n_spectra - 1,
        "complex_spectra": renderer.basis.n_spectra,
        "spectra": {
            "storage": renderer.storage,
            "padded_grid": list(renderer.padded_shape),
            "band_limit": json_number(renderer.band_limit),
            "from_cache": renderer.from_cache,
        },
        "quality": frame.quality,
        "antialias": frame.antialiased,
        "error_estimates": errors,
        "image_values": "line integrals of (value - floor) * w(value) along the view, in value x mm",
        "file_encoding": encoding,
        "timings_ms": timings,
    }


def _check_targets(out: Path, side: Path, overwrite: bool, given: str) -> None:
    """Refuse before any work what could not be written (so no image is left without its sidecar)."""
    if out.name in ("", ".", "..") or not out.suffix:
        raise UsageError(f"-o needs an image file name ending in .png, .tif/.tiff, .npy or .dcm, got {given!r}")
    if out.suffix.lower() not in IMAGE_SUFFIXES + DICOM_SUFFIXES:
        raise UsageError(f"unknown output type {out.suffix!r}: use .png, .tif/.tiff, .npy or .dcm")
    try:
        check_targets([out, side], overwrite)
    except OutputExistsError as exc:
        raise UsageError(str(exc).replace("(or confirm) ", "")) from None
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _say(text: str) -> None:
    """The result line on stdout; the files are written by then, so a closed or full stdout does not make
    the run a failure."""
    try:
        print(text, flush=True)
    except OSError:
        pass


def check_effects_options(args: argparse.Namespace) -> list[ColourClass] | None:
    """The colour classes the options of :func:`add_effects_options` ask for (None: one grey transfer function),
    with the depth cue and shading options checked: :class:`UsageError` (one line) for a bad one."""
    classes = _classes(args)
    if args.depth_cue is not None:
        try:
            check_strength(args.depth_cue)
        except ValueError as exc:
            raise UsageError(f"--depth-cue: {exc}") from None
    if args.relief is not None and args.shade is None:
        raise UsageError("--relief needs --shade DEG (the light direction)")
    for name in ("shade", "relief"):
        if getattr(args, name) is not None and not math.isfinite(getattr(args, name)):
            raise UsageError(f"--{name} must be a finite number, got {getattr(args, name)}")
    return classes


def _classes(args: argparse.Namespace) -> list[ColourClass] | None:
    """The colour classes the options ask for (None: one grey transfer function), checked in one line."""
    if args.classes is None and args.class_preset is None:
        return None
    if args.tau is not None or args.window is not None or args.below:
        raise UsageError("--class cannot be combined with --tau, --window or --below (each class has its own)")
    if args.classes is not None and args.class_preset is not None:
        raise UsageError("give --class or --class-preset, not both")
    if not (math.isfinite(args.class_soft) and args.class_soft >= 0):
        raise UsageError(f"--class-soft must be a width >= 0 in the data's units, got {args.class_soft}")
    if args.class_preset is not None:
        presets = load_presets()
        if args.class_preset not in presets:
            raise UsageError(f"unknown --class-preset {args.class_preset!r}; choose one of {', '.join(presets)}")
        return presets[args.class_preset]
    if len(args.classes) > MAX_CLASSES:
        raise UsageError(f"at most {MAX_CLASSES} --class options, got {len(args.classes)}")
    try:
        return [parse_class(spec, args.class_soft) for spec in args.classes]
    except ValueError as exc:
        raise UsageError(f"--class: {exc}") from None


def _depth_record(renderer: FourierRenderer, frame: Frame, strength: float, transfers: list[TransferFunction]) -> dict:
    z0, z1 = depth_range(renderer, frame.geometry, transfers)  # what the ramp spans: the kept object's depth
    a, b = frame.timings["depth_ramp"]
    return {
        "strength": strength,
        "weight": "a + b z, z in mm along the view from the image plane (through the image centre)",
        "a": a,
        "b_per_mm": b,
        "z_near_mm": z0,
        "z_far_mm": z1,
    }


def _render_classes(args, renderer: FourierRenderer, rotation: np.ndarray, classes: list[ColourClass]) -> tuple:
    """(rgb, planes, geometry, per-class records, depth record) of the colour classes."""
    depth = None
    if args.depth_cue is None:
        cv = ClassView(renderer, rotation, classes, args.quality)
        if args.quality == "final":
            cv.settle()
        images, geo, exact = list(cv.images), cv.geometry, list(cv.exact)
        if args.antialias:
            images = [suppress_ringing(im, renderer.voxels_per_pixel(geo)) for im in images]
    else:
        images, exact = [], []
        transfers = [c.transfer for c in classes]
        geo = renderer.geometry(rotation, args.quality)
        weights = ramp(args.depth_cue, *depth_range(renderer, geo, transfers))  # one ramp for every class
        for c in classes:
            if args.quality == "final":
                renderer.refine(c.transfer)
            f = depth_cued_frame(
                renderer, rotation, c.transfer, args.depth_cue, args.quality, weights=weights, geometry=geo
            )
            images.append(
                suppress_ringing(f.image, renderer.voxels_per_pixel(f.geometry)) if args.antialias else f.image
            )
            exact.append(renderer.refined_transfer == c.transfer)
            depth = _depth_record(renderer, f, args.depth_cue, transfers)
        geo = f.geometry
    if args.shade is not None:
        relief = 2.0 * geo.pixel_size if args.relief is None else args.relief
        images = [shade(im, geo.pixel_size, args.shade, relief) for im in images]
    records = [dict(c.to_dict(), exact=bool(e)) for c, e in zip(classes, exact)]
    return compose(images, classes), np.stack(images), geo, records, depth


def run(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.output)
    side = out.with_name(out.name + ".json") if out.name else Path(".json")
    _check_targets(out, side, args.overwrite, args.output)
    check_model_options(args)
    if args.size is not None and (args.size < 16 or args.size > 4096):
        raise UsageError(f"--size must be 16..4096 pixels, got {args.size}")
    if args.pixel_size is not None and not (math.isfinite(args.pixel_size) and args.pixel_size > 0):
        raise UsageError(f"--pixel-size must be a positive number of mm, got {args.pixel_size}")
    if args.size is not None and args.pixel_size is not None:
        raise UsageError("give --size (a square over the diagonal) or --pixel-size (the projected extent), not both")
    if args.floor is not None and not math.isfinite(args.floor):
        raise UsageError(f"--floor must be a finite value in the data's units, got {args.floor}")
    rotation = _rotation(args)
    classes = check_effects_options(args)
    if classes is None:
        _transfer(args)  # bad combinations and values before any work
    elif out.suffix.lower() in DICOM_SUFFIXES:
        raise UsageError("--class writes a colour image: use .png, .tif/.tiff or .npy, not .dcm")
    t0 = time.perf_counter()
    volume = _load(args)
    t1 = time.perf_counter()
    cache = default_cache()  # a second render of the same file skips preprocessing
    renderer = FourierRenderer(
        volume,
        basis=args.basis,
        n_spectra=args.terms + 1,
        floor=args.floor,
        image_size=args.size or DEFAULT_IMAGE_SIZE,
        cache=cache,
    )
    if classes is not None:
        return _run_classes(args, renderer, volume, rotation, classes, out, 1e3 * (t1 - t0), t1, cache)
    tf = _transfer(args, renderer)
    assert tf is not None
    t2 = time.perf_counter()
    kept = renderer.kept_fraction(tf)
    if kept == 0.0:
        lo, hi = renderer.value_range
        unit = f" {volume.units}" if volume.units else ""
        print(
            f"fvr render: warning: {tf.describe()} keeps no voxel (values {lo:g}..{hi:g}{unit} above the floor "
            f"{renderer.floor:g}): the image is black; choose a threshold or window inside that range",
            file=sys.stderr,
        )
    if args.quality == "final":
        renderer.refine(tf)  # the residual of this transfer function: the image becomes exact
    depth = None
    if args.depth_cue is not None:  # over the diagonal at --size (default DEFAULT_IMAGE_SIZE) pixels
        frame = depth_cued_frame(renderer, rotation, tf, args.depth_cue, args.quality)
        if args.antialias:
            shown = suppress_ringing(frame.image, renderer.voxels_per_pixel(frame.geometry))
            frame = dataclasses.replace(frame, image=shown, antialiased=True)
        depth = _depth_record(renderer, frame, args.depth_cue, [tf])
    elif args.size is None:  # the data's resolution over the view's projected extent
        view = View(renderer, renderer.fitted_geometry(rotation, args.quality, args.pixel_size), args.quality)
        frame = view.render(tf, antialias=args.antialias)
    else:
        frame = renderer.render(rotation, tf, args.quality, antialias=args.antialias)
    errors = renderer.error_estimate(rotation, tf, frame)
    t3 = time.perf_counter()
    timings = {
        "load": 1e3 * (t1 - t0),
        "preprocess": 1e3 * (t2 - t1),
        "render": 1e3 * (t3 - t2),
        **{f"render_{k}": v for k, v in frame.timings.items()},
    }
    json_errors = {k: (json_number(v) if isinstance(v, float) else v) for k, v in errors.items()}
    if kept == 0.0:  # a relative error against an empty reference is undefined (NaN)
        json_errors["note"] = "the transfer function keeps no voxel: there is no image to be relative to"
    shading = None
    if args.shade is not None:
        relief = 2.0 * frame.geometry.pixel_size if args.relief is None else args.relief
        frame = dataclasses.replace(frame, image=shade(frame.image, frame.geometry.pixel_size, args.shade, relief))
        shading = {
            "light_angle_deg": args.shade,
            "relief_mm": relief,
            "image": "line integrals + relief_mm x their derivative along the light (fvr_core.shading)",
        }

    def record(enc: dict) -> dict:
        out = sidecar(frame, renderer, volume, json_errors, timings, enc)
        if shading is not None:
            out["shading"] = shading
        if depth is not None:
            out["depth_cue"] = depth
        return out

    if out.suffix.lower() in DICOM_SUFFIXES:
        identity = volume.meta.get("dicom_identity") or None
        if identity is None and args.patient_name:
            identity = {"PatientName": args.patient_name}
        publish_dicom(
            out,
            frame.image,
            record,
            overwrite=args.overwrite,
            rotation=frame.geometry.rotation,
            pixel_size_mm=frame.geometry.pixel_size,
            identity=identity,
            units=volume.units,
            description=series_description(
                tf.describe() + (f" {volume.units}" if volume.units else ""), frame.geometry.rotation
            ),
        )
    else:
        publish_image(out, frame.image, record, pixel_size_mm=frame.geometry.pixel_size, overwrite=args.overwrite)
    err = errors["image_relative_error"]
    err_text = f"{100 * err:.1f} %" if math.isfinite(err) else "undefined (nothing kept)"
    _say(
        f"{out}: {frame.image.shape[1]}x{frame.image.shape[0]} {tf.describe()}, {renderer.basis.describe()}, "
        f"estimated image error {err_text} (paper bound {100 * errors['paper_bound']:.1f} %)"
    )
    cache.wait()  # the cache entry is written in the background: let it finish before the process ends
    return 0


def _run_classes(args, renderer, volume, rotation, classes, out: Path, load_ms: float, t1: float, cache) -> int:
    """``fvr render --class ...``: the colour classes composed into one RGB image, with its sidecar."""
    t2 = time.perf_counter()
    rgb, planes, geo, records, depth = _render_classes(args, renderer, rotation, classes)
    t3 = time.perf_counter()

    def record(enc: dict) -> dict:
        doc = {
            "volume": {
                "name": volume.name,
                "shape": list(volume.shape),
                "spacing_mm": list(volume.spacing),
                "crop": crop_record(volume),
            },
            "geometry": geo.to_dict(),
            "value_floor": renderer.floor,
            "classes": records,
            "basis": renderer.basis.name,
            "complex_spectra": renderer.basis.n_spectra,
            "quality": args.quality,
            "image_values": "RGB = sum over the classes of weight x colour x the line integrals of "
            "(value - floor) * w_class(value), value x mm; the .npy holds the class images, one plane each",
            "file_encoding": enc,
            "timings_ms": {"load": load_ms, "preprocess": 1e3 * (t2 - t1), "render": 1e3 * (t3 - t2)},
        }
        if depth is not None:
            doc["depth_cue"] = depth
        if args.shade is not None:
            doc["shading"] = {
                "light_angle_deg": args.shade,
                "relief_mm": 2.0 * geo.pixel_size if args.relief is None else args.relief,
            }
        return doc

    publish_colour_image(out, rgb, planes, record, pixel_size_mm=geo.pixel_size, overwrite=args.overwrite)
    exact = "exact" if all(r["exact"] for r in records) else "from the basis"
    _say(f"{out}: {rgb.shape[1]}x{rgb.shape[0]} RGB of {len(classes)} colour classes ({exact})")
    cache.wait()
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``fvr render``; ``argv`` excludes the program name and the word ``render``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        with one_line_warnings("fvr render"):
            return run(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2), already printed
        return int(exc.code or 0)
    except KeyboardInterrupt:
        print("fvr render: interrupted", file=sys.stderr)
        return 130
    except PreprocessCancelled as exc:
        print(f"fvr render: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"fvr render: error: {out_of_memory_message()}", file=sys.stderr)
        return 2
    except OSError as exc:
        if exc.errno == errno.ENOMEM:  # "[Errno 12] Cannot allocate memory" from a memory map or a thread
            print(f"fvr render: error: {out_of_memory_message()}", file=sys.stderr)
            return 2
        print(f"fvr render: error: {str(exc).replace(chr(10), ' ') or type(exc).__name__}", file=sys.stderr)
        return 2
    except (ValueError, TypeError, NotEnoughMemoryError) as exc:
        msg = str(exc).replace("\n", " ") or type(exc).__name__
        print(f"fvr render: error: {msg}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug, not the user's input: still one line (FVR_DEBUG=1 shows the traceback)
        if os.environ.get("FVR_DEBUG"):
            raise
        msg = str(exc).replace("\n", " ") or "no message"
        print(
            f"fvr render: error: could not render ({type(exc).__name__}: {msg}); this is a bug, please report "
            "it with the command (FVR_DEBUG=1 shows the details)",
            file=sys.stderr,
        )
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
