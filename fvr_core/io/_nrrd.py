"""NRRD reader: attached (``.nrrd``) and detached (``.nhdr``) headers, every NRRD encoding of the teem library
but ``zrl``, ``line skip``/``byte skip`` (incl. ``-1``), ``key:=value`` pairs and multi-file data
(``data file: name.%d min max step [subdim]`` and ``data file: LIST``).

Field values are parsed by pynrrd (``nrrd.read_header``); the header's lines and the data are handled here,
because pynrrd reads neither multi-file data nor in chunks (no progress, cancel or downsampling while reading),
and it mistakes a ``byte skip:= -1`` key/value pair for the ``byte skip`` field.
"""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np

from ._common import (
    SPACING_HINT,
    ReadPlan,
    Selection,
    Task,
    check_axis_sizes,
    check_min_size,
    fmt_int,
    fmt_shape,
    geometry_from_axes,
    modality_from_text,
    open_regular,
    squeeze_to_3d,
    volume_dtype,
)
from ._errors import CorruptFileError, NotAVolumeError, UnsupportedDataTypeError, UnsupportedFormatError
from ._stream import ENCODINGS, DataSource, read_sources

_MAX_HEADER = 8 << 20
_MAX_FILES = 1 << 20
_VERSIONS = range(1, 6)  # NRRD0001 .. NRRD0005, the versions teem (and pynrrd) define

_TYPES = {
    **dict.fromkeys(["signed char", "int8", "int8_t"], "i1"),
    **dict.fromkeys(["uchar", "unsigned char", "uint8", "uint8_t"], "u1"),
    **dict.fromkeys(["short", "short int", "signed short", "signed short int", "int16", "int16_t"], "i2"),
    **dict.fromkeys(["ushort", "unsigned short", "unsigned short int", "uint16", "uint16_t"], "u2"),
    **dict.fromkeys(["int", "signed int", "int32", "int32_t"], "i4"),
    **dict.fromkeys(["uint", "unsigned int", "uint32", "uint32_t"], "u4"),
    **dict.fromkeys(
        ["longlong", "long long", "long long int", "signed long long", "signed long long int", "int64", "int64_t"],
        "i8",
    ),
    **dict.fromkeys(["ulonglong", "unsigned long long", "unsigned long long int", "uint64", "uint64_t"], "u8"),
    "float": "f4",
    "double": "f8",
}

_ALIASES = {
    "datafile": "data file",
    "lineskip": "line skip",
    "byteskip": "byte skip",
    "spacedimension": "space dimension",
    "spaceunits": "space units",
    "spaceorigin": "space origin",
    "spacedirections": "space directions",
    "centers": "centerings",
    "axismins": "axis mins",
    "axismaxs": "axis maxs",
    "oldmin": "old min",
    "oldmax": "old max",
    "sampleunits": "sample units",
}

# world = LPS; per NRRD space: sign to multiply each coordinate by (None: no anatomical meaning)
_SPACES = {
    "right-anterior-superior": (-1, -1, 1),
    "ras": (-1, -1, 1),
    "left-anterior-superior": (1, -1, 1),
    "las": (1, -1, 1),
    "left-posterior-superior": (1, 1, 1),
    "lps": (1, 1, 1),
    "right-anterior-superior-time": (-1, -1, 1),
    "rast": (-1, -1, 1),
    "left-anterior-superior-time": (1, -1, 1),
    "last": (1, -1, 1),
    "left-posterior-superior-time": (1, 1, 1),
    "lpst": (1, 1, 1),
    "scanner-xyz": None,
    "scanner-xyz-time": None,
    "3d-right-handed": None,
    "3d-left-handed": None,
    "3d-right-handed-time": None,
    "3d-left-handed-time": None,
}

_COMPONENT_KINDS = {
    "stub",
    "scalar",
    "complex",
    "2-vector",
    "3-color",
    "rgb-color",
    "hsv-color",
    "xyz-color",
    "4-color",
    "rgba-color",
    "3-vector",
    "3-gradient",
    "3-normal",
    "4-vector",
    "quaternion",
    "2d-symmetric-matrix",
    "2d-masked-symmetric-matrix",
    "2d-matrix",
    "2d-masked-matrix",
    "3d-symmetric-matrix",
    "3d-masked-symmetric-matrix",
    "3d-matrix",
    "3d-masked-matrix",
    "vector",
    "covariant-vector",
    "normal",
    "list",
    "point",
}

_UNIT_MM = {
    "mm": 1.0,
    "millimeter": 1.0,
    "millimeters": 1.0,
    "cm": 10.0,
    "m": 1000.0,
    "meter": 1000.0,
    "meters": 1000.0,
    "um": 1e-3,
    "µm": 1e-3,
    "micron": 1e-3,
    "microns": 1e-3,
    "nm": 1e-6,
}


class NrrdHeader:
    """The parsed header: ``fields`` (pynrrd-parsed values), ``pairs`` (``key:=value`` strings),
    ``data_offset`` (byte where attached data start, or None), ``list_files`` (``data file: LIST`` names)."""

    def __init__(self) -> None:
        self.fields: dict = {}
        self.raw: dict[str, str] = {}
        self.pairs: dict[str, str] = {}
        self.data_offset: int | None = None
        self.list_files: list[str] = []
        self.magic = ""


def is_nrrd(head: bytes) -> bool:
    return head.startswith(b"NRRD00") and head[6:8].isdigit()


def _parse_value(field: str, value: str, magic: str, name: str, path: Path):
    import nrrd  # pynrrd

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return nrrd.read_header([magic, f"{field}: {value}"])[field]
    except Exception as exc:
        raise CorruptFileError(
            f"{name}: the header field '{field}: {value[:80]}' cannot be parsed ({type(exc).__name__}: {exc}); "
            "fix the header",
            path,
        ) from None


def read_header(path: Path, name: str) -> NrrdHeader:
    """Split the header of ``path`` into fields and key/value pairs and find where attached data start."""
    with open_regular(path, name) as fh:  # never a FIFO or a device; "permission denied" says so
        try:
            head = fh.read(_MAX_HEADER)
            at_eof = not fh.read(1)
        except OSError as exc:
            raise CorruptFileError(f"{name}: cannot be read ({exc.strerror or exc})", path) from None
    if not is_nrrd(head):
        raise CorruptFileError(f"{name}: does not start with an NRRD magic line (NRRD000x); not an NRRD file", path)
    hdr = NrrdHeader()
    pos = 0
    lines: list[tuple[str, int]] = []
    ended = False
    while pos < len(head):
        nl = head.find(b"\n", pos)
        if nl < 0:
            if not at_eof:
                break
            nl = len(head)
        line = head[pos:nl].decode("latin-1").rstrip("\r")
        pos = nl + 1
        if line.strip() == "" and lines:
            ended = True
            break
        lines.append((line, pos))
    if not ended and not at_eof:
        raise CorruptFileError(
            f"{name}: its header does not end within {fmt_int(_MAX_HEADER)} bytes (no blank line before the data); "
            "the file is damaged",
            path,
        )
    hdr.data_offset = pos if ended else None
    hdr.magic = lines[0][0].strip()
    if not hdr.magic[4:].isdigit():
        raise CorruptFileError(f"{name}: bad NRRD magic line {hdr.magic[:20]!r}", path)
    if int(hdr.magic[4:]) not in _VERSIONS:
        raise UnsupportedFormatError(
            f"{name}: its magic line {hdr.magic[:20]!r} names NRRD format version {int(hdr.magic[4:])}, which is not "
            f"supported (only NRRD000{_VERSIONS[0]} to NRRD000{_VERSIONS[-1]} are); fix the first line (e.g. "
            "NRRD0005) if the file is otherwise a standard NRRD, or re-save it with 3D Slicer or unu",
            path,
        )
    in_list = False
    for line, _ in lines[1:]:
        if in_list:
            if line.strip():
                hdr.list_files.append(line.strip())
            continue
        if line.startswith("#"):
            continue
        kv = line.find(":=")
        colon = line.find(":")
        if colon < 0:
            raise CorruptFileError(
                f"{name}: header line {line[:60]!r} is neither a 'field: value' nor a 'key:=value' line; fix the "
                "header (a blank line must separate it from attached data)",
                path,
            )
        if kv == colon:
            hdr.pairs[line[:kv]] = line[kv + 2 :]
            continue
        field = line[:colon].strip().lower()
        field = _ALIASES.get(field.replace(" ", ""), field)
        value = line[colon + 1 :].strip()
        if field in hdr.raw:
            raise CorruptFileError(f"{name}: the header has the field '{field}' twice; remove one", path)
        hdr.raw[field] = value
        if field == "data file" and value.split()[:1] == ["LIST"]:
            in_list = True
            hdr.fields[field] = value
            continue
        if field in ("data file", "content", "space", "encoding", "type", "endian", "sample units"):
            hdr.fields[field] = value
        else:
            hdr.fields[field] = _parse_value(field, value, hdr.magic, name, path)
    return hdr


def _require(hdr: NrrdHeader, field: str, name: str, path: Path):
    if field not in hdr.fields:
        raise CorruptFileError(f"{name}: the NRRD header has no '{field}' field, which is required; add it", path)
    return hdr.fields[field]


def _int_field(hdr: NrrdHeader, field: str, default: int, name: str, path: Path) -> int:
    v = hdr.fields.get(field, default)
    if isinstance(v, (int, np.integer)):
        return int(v)
    raise CorruptFileError(f"{name}: the field '{field}' must be a whole number, got {v!r}", path)


def _data_files(hdr: NrrdHeader, name: str, path: Path) -> tuple[list[Path], int | None]:
    """Data files named by 'data file' (absolute, or relative to the header's folder) and the subdim."""
    value = str(hdr.fields["data file"]).strip()
    base = path.parent
    toks = value.split()
    subdim = None
    if toks[:1] == ["LIST"]:
        if len(toks) > 1:
            try:
                subdim = int(toks[1])
            except ValueError:
                raise CorruptFileError(f"{name}: 'data file: {value}' has a bad sub-dimension", path) from None
        names = hdr.list_files
        if not names:
            raise CorruptFileError(
                f"{name}: 'data file: LIST' must be followed by the data file names, one per line; none found", path
            )
    elif len(toks) >= 4 and "%" in toks[0]:
        try:
            lo, hi, step = (int(t) for t in toks[1:4])
            subdim = int(toks[4]) if len(toks) > 4 else None
        except ValueError:
            raise CorruptFileError(
                f"{name}: 'data file: {value}' is not of the form '<format> <min> <max> <step> [<subdim>]'", path
            ) from None
        if step == 0:
            raise CorruptFileError(f"{name}: 'data file: {value}' has step 0; use 1 (or -1)", path)
        ids = range(lo, hi + 1, step) if step > 0 else range(lo, hi - 1, step)
        if len(ids) == 0 or len(ids) > _MAX_FILES:
            raise CorruptFileError(
                f"{name}: 'data file: {value}' names {len(ids)} files; check min, max and step", path
            )
        try:
            names = [toks[0] % i for i in ids]
        except (TypeError, ValueError, OverflowError):
            raise CorruptFileError(
                f"{name}: the file name format {toks[0]!r} in 'data file' is not a printf pattern with one "
                "integer (e.g. slice.%03d)",
                path,
            ) from None
        if len(toks) > 5:
            raise CorruptFileError(f"{name}: 'data file: {value}' has too many parts", path)
    else:
        names = [value]
    for n in names:
        if not n or any(ord(c) < 32 for c in n):
            raise CorruptFileError(
                f"{name}: the data file name {n!r} in 'data file' contains control characters; fix the header", path
            )
    return [Path(n) if Path(n).is_absolute() else base / n for n in names], subdim


def _check_directions(raw: str, dirs: np.ndarray, name: str, path: Path) -> None:
    """Refuse a 'space directions' vector holding nan or inf (pynrrd parses it, like 'none', into NaNs)."""
    tokens = re.findall(r"\([^)]*\)|\bnone\b", raw, flags=re.IGNORECASE)
    if len(tokens) != len(dirs):
        return
    for a, tok in enumerate(tokens):
        if tok.lower() != "none" and not np.all(np.isfinite(dirs[a])):
            raise CorruptFileError(
                f"{name}: its header field 'space directions: {raw[:120]}' holds values that are not finite numbers "
                f"(axis {a + 1}: {tok}); fix the header: give each spatial axis a vector of finite numbers, e.g. "
                "(1,0,0), and 'none' only to non-spatial axes",
                path,
            )


def _spacings_disagreement(hdr: NrrdHeader, dirs: np.ndarray, keep: list[int], spacing: np.ndarray, name: str) -> str:
    """The warning when 'spacings' (ignored: 'space directions' give the geometry) disagree with the lengths of
    the direction vectors by more than 1e-3 (relative) on a spatial axis, else ``''``. NaN spacings (what teem
    writes beside space directions) say nothing and are skipped."""
    sp = hdr.fields.get("spacings")
    if sp is None:
        return ""
    sp = np.asarray(sp, dtype=float).reshape(-1)
    if sp.size != dirs.shape[0]:
        return ""
    lengths = np.linalg.norm(dirs[keep][:, :3], axis=1)  # in the file's units, like 'spacings'
    given = np.abs(sp[keep])
    bad = np.isfinite(given) & (np.abs(given - lengths) > 1e-3 * lengths)
    if not np.any(bad):
        return ""
    which = [str(keep[c] + 1) for c in np.nonzero(bad)[0]]
    axes = f"axis {which[0]}" if len(which) == 1 else f"axes {', '.join(which)}"
    return (
        f"{name}: its header field 'spacings: {hdr.raw.get('spacings', '')[:80]}' disagrees with the lengths of its "
        f"'space directions' ({' '.join(f'{v:g}' for v in lengths)}) on {axes}; the space directions were "
        f"used (voxel size {' x '.join(f'{v:g}' for v in spacing)} mm): remove 'spacings' or make them agree, or "
        f"give the spacing with {SPACING_HINT}"
    )


def plan_nrrd(path: Path, name: str) -> ReadPlan:
    """Read the header of an NRRD file and plan the read of its voxels."""
    hdr = read_header(path, name)
    f = hdr.fields
    dim = _int_field(hdr, "dimension", 0, name, path) if "dimension" in f else _require(hdr, "dimension", name, path)
    raw_sizes = np.asarray(_require(hdr, "sizes", name, path)).reshape(-1)
    if raw_sizes.dtype.kind not in "iu":
        raise CorruptFileError(f"{name}: 'sizes' must be whole numbers, got {hdr.raw.get('sizes')!r}", path)
    sizes = [int(s) for s in raw_sizes]
    if dim < 1 or len(sizes) != dim:
        raise CorruptFileError(
            f"{name}: 'dimension: {dim}' but 'sizes' lists {len(sizes)} numbers; they must agree", path
        )
    if min(sizes) < 1:
        raise CorruptFileError(f"{name}: 'sizes: {hdr.raw.get('sizes')}' has a size below 1; fix the header", path)
    check_axis_sizes(name, sizes, path)
    tname = str(_require(hdr, "type", name, path)).strip().lower()
    if tname == "block":
        raise UnsupportedDataTypeError(
            f"{name}: holds 'block' (opaque) values, not numbers; only numeric volumes can be rendered", path
        )
    if tname not in _TYPES:
        raise UnsupportedDataTypeError(
            f"{name}: the NRRD type {tname!r} is unknown; use a standard type such as 'short' or 'float'", path
        )
    base_dtype = np.dtype(_TYPES[tname])
    enc_name = str(_require(hdr, "encoding", name, path)).strip().lower()
    if enc_name not in ENCODINGS:
        raise UnsupportedFormatError(
            f"{name}: its data use the NRRD encoding {enc_name!r}, which is not supported; re-save it with raw, "
            "gzip, bzip2 or ASCII encoding (e.g. with 3D Slicer or unu save)",
            path,
        )
    encoding = ENCODINGS[enc_name]
    endian = str(f.get("endian", "")).strip().lower()
    if base_dtype.itemsize > 1 and encoding != "ascii":
        if endian not in ("little", "big"):
            if not endian:
                raise CorruptFileError(
                    f"{name}: the header has no 'endian' field, needed for {base_dtype.itemsize * 8}-bit data; add "
                    "'endian: little' (most files) or 'endian: big'",
                    path,
                )
            raise CorruptFileError(f"{name}: 'endian: {endian}' must be 'little' or 'big'", path)
    file_dtype = base_dtype.newbyteorder(">" if endian == "big" else "<")
    line_skip = _int_field(hdr, "line skip", 0, name, path)
    byte_skip = _int_field(hdr, "byte skip", 0, name, path)
    if line_skip < 0:
        raise CorruptFileError(f"{name}: 'line skip: {line_skip}' must be 0 or more", path)
    if byte_skip < -1:
        raise CorruptFileError(
            f"{name}: 'byte skip: {byte_skip}' is invalid: it must be a count of bytes >= 0, or -1 to take the data "
            "from the end of the file; fix the header",
            path,
        )
    if byte_skip == -1 and encoding in ("ascii", "hex"):
        raise CorruptFileError(f"{name}: 'byte skip: -1' cannot be used with {encoding} encoding; remove it", path)

    # -------------------------------------------------------------------------------- axes and squeezing
    space = str(f.get("space", "")).strip()
    flip = None
    space_dim = None
    if space:
        key = space.lower()
        if key not in _SPACES:
            raise UnsupportedFormatError(
                f"{name}: its 'space: {space}' is not an NRRD space this reader knows; use e.g. "
                "left-posterior-superior",
                path,
            )
        flip = _SPACES[key]
        space_dim = 4 if key.endswith("time") or key in ("rast", "last", "lpst") else 3
    elif "space dimension" in f:
        space_dim = _int_field(hdr, "space dimension", 3, name, path)
    dirs = None
    if "space directions" in f:
        dirs = np.asarray(f["space directions"], dtype=float)
        if dirs.ndim != 2 or dirs.shape[0] != dim:
            raise CorruptFileError(
                f"{name}: 'space directions' must give one vector (or 'none') per axis, {dim} in all", path
            )
        if space_dim is not None and dirs.shape[1] != space_dim:
            raise CorruptFileError(
                f"{name}: 'space directions' vectors have {dirs.shape[1]} components but the space has {space_dim}",
                path,
            )
        if dirs.shape[1] < 3:
            raise NotAVolumeError(
                f"{name}: lies in a {dirs.shape[1]}-D space, so it is not a 3-D volume; open a 3-D scan", path
            )
        _check_directions(hdr.raw.get("space directions", ""), dirs, name, path)
    kinds = [str(k).lower() for k in f.get("kinds", [])] if isinstance(f.get("kinds"), list) else []
    if kinds and len(kinds) != dim:
        raise CorruptFileError(f"{name}: 'kinds' lists {len(kinds)} entries for {dim} axes; they must agree", path)
    spatial = []
    for a in range(dim):
        if dirs is not None:
            spatial.append(bool(np.all(np.isfinite(dirs[a]))))
        else:
            spatial.append(not (kinds and kinds[a] in _COMPONENT_KINDS))
    original = f"{dim}-D, sizes {' '.join(map(str, sizes))}"
    comp_axes = [a for a in range(dim) if not spatial[a] and sizes[a] > 1]
    if comp_axes and dim >= 3:
        a = comp_axes[0]
        what = f"kind '{kinds[a]}'" if kinds else "no space direction ('none')"
        raise NotAVolumeError(
            f"{name}: is {original}; axis {a + 1} ({what}) holds {sizes[a]} values per voxel (components or a "
            "list), not a spatial axis, so this is not a 3-D scalar volume; extract one component first",
            path,
        )
    keep = squeeze_to_3d(
        name, sizes, path, droppable=[not s for s in spatial], what="sizes " + " ".join(map(str, sizes))
    )
    shape3 = (sizes[keep[0]], sizes[keep[1]], sizes[keep[2]])
    check_min_size(name, shape3, path, original=original if dim != 3 else "")
    if not all(spatial[a] for a in keep):
        raise NotAVolumeError(
            f"{name}: is {original} but not every axis is spatial (some have 'none' as space direction), so it is "
            "not a 3-D volume",
            path,
        )

    # --------------------------------------------------------------------------------------- geometry
    notes: list[str] = []
    warns: list[str] = []
    units = f.get("space units")
    unit_scale = np.ones(3)
    if isinstance(units, list) and units:
        for c, u in enumerate(units[:3]):
            s = _UNIT_MM.get(str(u).strip().lower())
            if s is None:
                notes.append(f"unknown space unit {u!r} taken as mm")
            else:
                unit_scale[c] = s
    sign = np.asarray(flip if flip is not None else (1, 1, 1), float)
    spacing_warns: list[str] = []
    spacing_in_file = True
    if dirs is not None:
        axes = np.stack([dirs[a][:3] for a in keep], axis=1) * (sign * unit_scale)[:, None]
        spacing, direction = geometry_from_axes(name, axes, path)
        disagree = _spacings_disagreement(hdr, dirs, keep, spacing, name)
        if disagree:
            notes.append("'spacings' disagree with the lengths of 'space directions'; the directions were used")
            spacing_warns.append(disagree)
    else:
        sp = f.get("spacings")
        spacing = np.ones(3)
        direction = np.eye(3)
        if sp is not None:
            sp = np.asarray(sp, dtype=float).reshape(-1)
            if sp.size != dim:
                raise CorruptFileError(f"{name}: 'spacings' lists {sp.size} numbers for {dim} axes", path)
            for c, a in enumerate(keep):
                v = float(sp[a])
                if not math.isfinite(v) or v == 0:
                    why = "is 0" if v == 0 else f"is not a finite number ({v:g})"
                    notes.append(f"spacing of axis {a + 1} {why}; 1 mm assumed")
                    spacing_warns.append(
                        f"{name}: its header field 'spacings: {hdr.raw.get('spacings', '')[:80]}' gives axis {a + 1} "
                        f"a spacing that {why}; 1 mm was assumed for that axis: fix the header's spacings"
                    )
                    v = 1.0
                spacing[c] = abs(v)
                if v < 0:
                    direction[:, c] = -direction[:, c]
        else:
            notes.append("no spacing in the header; 1 mm assumed")
            spacing_in_file = False
            spacing_warns.append(
                f"{name}: its header has neither 'space directions' nor 'spacings': 1 mm isotropic "
                f"voxel spacing was assumed; give the real spacing with {SPACING_HINT}"
            )
        if flip is None and not space:
            notes.append("no 'space' field: index axes taken as the patient's L, P, S axes")
    origin = np.zeros(3)
    if "space origin" in f:
        o = np.asarray(f["space origin"], dtype=float).reshape(-1)
        if o.size < 3 or not np.all(np.isfinite(o[:3])):
            raise CorruptFileError(
                f"{name}: 'space origin: {hdr.raw.get('space origin')}' is not 3 finite numbers", path
            )
        origin = o[:3] * sign * unit_scale
    if flip is None and space:
        notes.append(f"space '{space}' has no anatomical orientation: taken as LPS")

    # ------------------------------------------------------------------------------------ data sources
    total_bytes = math.prod(sizes) * base_dtype.itemsize
    if "data file" in f:
        files, subdim = _data_files(hdr, name, path)
        n = len(files)
        if subdim is not None:
            if not 1 <= subdim <= dim or math.prod(sizes[subdim:]) != n:
                raise CorruptFileError(
                    f"{name}: 'data file' names {n} files with sub-dimension {subdim}, which does not match "
                    f"sizes {' '.join(map(str, sizes))} (the files must cover the last {dim - subdim} axes)",
                    path,
                )
        elif math.prod(sizes) % n:
            raise CorruptFileError(
                f"{name}: 'data file' names {n} files, which do not split {fmt_shape(sizes)} voxels evenly", path
            )
        per = total_bytes // n
        sources = [DataSource(p, encoding, per, 0, line_skip, byte_skip, f"{name}: data file {p.name}") for p in files]
        meta_files = [str(p) for p in files]
    else:
        if hdr.data_offset is None:
            raise CorruptFileError(
                f"{name}: the header has neither attached data (a blank line, then the data) nor a 'data file' "
                "field; the file is incomplete",
                path,
            )
        sources = [DataSource(path, encoding, total_bytes, hdr.data_offset, line_skip, byte_skip, name)]
        meta_files = [str(path)]

    out_dtype = volume_dtype(base_dtype, name, path)

    def extra(sel: Selection) -> int:
        biggest = max(s.nbytes for s in sources)
        if encoding == "ascii":
            return total_bytes // base_dtype.itemsize * 80
        if encoding == "hex":
            return 4 * total_bytes
        if byte_skip == -1 and encoding in ("gzip", "bzip2"):
            return 2 * biggest
        return 0  # streamed: a few MiB of buffers only

    def read(sel: Selection, task: Task) -> np.ndarray:
        return read_sources(sources, shape3, file_dtype, sel, out_dtype, task, name)

    # -------------------------------------------------------------------------------- modality and units
    modality = ""
    units_val = ""
    for key, text in hdr.pairs.items():
        lk = key.strip().lower()
        if "modality" in lk and text.strip():
            m = text.strip().upper()
            modality = "MR" if m in ("MR", "MRI") else m
        if lk in ("units", "unit", "value units", "intensity units") and text.strip().upper() in ("HU", "HOUNSFIELD"):
            units_val = "HU"
    su = str(f.get("sample units", "")).strip().strip('"').upper()
    if su in ("HU", "HOUNSFIELD", "HOUNSFIELD UNITS"):
        units_val = "HU"
    if units_val == "HU" and not modality:
        modality = "CT"
    hint = modality_from_text(str(f.get("content", ""))) or modality_from_text(path.name)
    meta = {
        "format": "NRRD",
        "nrrd_header": dict(hdr.raw),
        "nrrd_fields": dict(hdr.pairs),
        "data_files": meta_files if len(meta_files) <= 16 else meta_files[:3] + ["..."] + meta_files[-1:],
        "encoding": encoding,
        "source_space": space or "(none)",
    }
    if notes:
        meta["geometry_notes"] = notes
    return ReadPlan(
        path=path,
        name=name,
        shape=shape3,
        dtype=out_dtype,
        read=read,
        spacing=spacing,
        origin=origin,
        direction=direction,
        modality=modality or ("MR" if hint == "MR" else ""),
        units=units_val,
        ct_hint=hint == "CT",
        format="NRRD",
        meta=meta,
        warnings=warns,
        spacing_in_file=spacing_in_file,
        spacing_warnings=spacing_warns,
        extra_bytes=extra,
    )
