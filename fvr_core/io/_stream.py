"""Streaming decoder for voxel data stored in file order (i fastest): raw, gzip, bzip2, ASCII and hex.

Used by the NRRD reader (attached, detached and multi-file data) and the headerless raw reader. Data are read
in chunks of whole k-planes, so progress and cancel work during long reads and a crop/downsample needs
memory only for its output.
"""

from __future__ import annotations

import bz2
import zlib
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._common import Selection, Task, fmt_int, open_regular
from ._errors import (
    CorruptFileError,
    NotARegularFileError,
    SizeMismatchError,
    UnsupportedFormatError,
    VolumeLoadError,
    VolumeNotFoundError,
)

_CHUNK = 1 << 22  # bytes read per step

ENCODINGS = {
    "raw": "raw",
    "gz": "gzip",
    "gzip": "gzip",
    "bz2": "bzip2",
    "bzip2": "bzip2",
    "txt": "ascii",
    "text": "ascii",
    "ascii": "ascii",
    "hex": "hex",
}


@dataclass(frozen=True)
class DataSource:
    """One file holding (part of) the voxel data.

    Parameters
    ----------
    path : Path
        File to read.
    encoding : str
        ``'raw'``, ``'gzip'``, ``'bzip2'``, ``'ascii'`` or ``'hex'``.
    nbytes : int
        Decoded bytes of voxel data this file contributes (for ASCII: values * itemsize).
    offset : int
        Bytes to skip before anything else (an attached header).
    line_skip : int
        Lines to skip after ``offset`` (NRRD ``line skip``).
    byte_skip : int
        Bytes to skip after the lines; for raw and compressed data -1 means "the data are the last ``nbytes``
        (decoded) bytes" (NRRD ``byte skip: -1``).
    label : str
        How messages name this file (e.g. ``"quarter.nhdr: data file quarter.17"``).
    """

    path: Path
    encoding: str
    nbytes: int
    offset: int = 0
    line_skip: int = 0
    byte_skip: int = 0
    label: str = ""


class PlaneSink:
    """Collects a stream of file-order bytes into the selected ``(i, j, k)`` output array."""

    def __init__(self, shape: tuple[int, int, int], file_dtype: np.dtype, sel: Selection, out_dtype: np.dtype) -> None:
        self.ni, self.nj, self.nk = (int(s) for s in shape)
        self.file_dtype = np.dtype(file_dtype)
        self.plane_bytes = self.ni * self.nj * self.file_dtype.itemsize
        self.sel = sel
        self.isl, self.jsl, _ = sel.slices()
        self.ks = sel.axis_indices(2)
        self.out = np.empty(sel.out_shape, dtype=out_dtype, order="F")
        self.k = 0
        self.pending = bytearray()
        self.fed = 0

    @property
    def total_bytes(self) -> int:
        return self.plane_bytes * self.nk

    def feed(self, data: bytes | bytearray | memoryview) -> None:
        mv = memoryview(data).cast("B")
        if len(mv) == 0:
            return
        if self.fed + len(mv) > self.total_bytes:  # callers check sizes first; this guards the output array
            raise ValueError("more data than the volume holds")
        self.fed += len(mv)
        if self.pending:
            need = self.plane_bytes - len(self.pending)
            self.pending += mv[:need]
            mv = mv[need:]
            if len(self.pending) < self.plane_bytes:
                return
            self._planes(memoryview(self.pending), 1)
            self.pending = bytearray()
        n = len(mv) // self.plane_bytes
        if n:
            self._planes(mv[: n * self.plane_bytes], n)
        if len(mv) > n * self.plane_bytes:
            self.pending += mv[n * self.plane_bytes :]

    def _planes(self, mv: memoryview, n: int) -> None:
        k0 = self.k
        self.k += n
        ks = self.ks
        # output planes whose source k falls in [k0, k0 + n)
        if ks.step > 0:
            first = max(0, -(-(k0 - ks.start) // ks.step))
            wanted = [kk for kk in range(first, len(ks)) if ks[kk] < k0 + n]
        else:  # pragma: no cover - selections always step forward
            wanted = [kk for kk in range(len(ks)) if k0 <= ks[kk] < k0 + n]
        if not wanted:
            return
        arr = np.frombuffer(mv, dtype=self.file_dtype, count=n * self.ni * self.nj).reshape(n, self.nj, self.ni)
        src = [ks[kk] - k0 for kk in wanted]
        block = arr[src[0] : src[-1] + 1 : ks.step] if len(src) > 1 else arr[src[0] : src[0] + 1]
        self.out[:, :, wanted[0] : wanted[-1] + 1] = block[:, self.jsl, self.isl].transpose(2, 1, 0)

    def finish(self, name: str, path: Path | None) -> np.ndarray:
        if self.fed != self.total_bytes:
            raise SizeMismatchError(
                f"{name}: the data hold {fmt_int(self.fed)} bytes but {fmt_int(self.total_bytes)} are needed; "
                "the file is truncated or the header's sizes are wrong",
                path,
                expected=self.total_bytes,
                actual=self.fed,
            )
        return self.out


def _open(src: DataSource):
    """Open a data file, only when it is a regular file (a FIFO named by a header would block for ever)."""
    label = src.label or src.path.name
    try:
        return open_regular(
            src.path, label, what="name the data file itself in the header (copy the data into a file first)"
        )
    except VolumeNotFoundError:
        raise VolumeNotFoundError(
            f"{label}: the file {src.path} does not exist; put the data file next to its header "
            "(or fix the file name in the header)",
            src.path,
        ) from None
    except NotARegularFileError as exc:
        if exc.kind == "a folder":
            raise CorruptFileError(f"{label}: {src.path} is a folder, not a data file", src.path) from None
        raise


def _skip_lines(fh, n: int, src: DataSource) -> None:
    for _ in range(n):
        line = fh.readline(1 << 20)
        if not line or not line.endswith(b"\n") and len(line) >= (1 << 20):
            raise CorruptFileError(
                f"{src.label}: ends (or has no line break) while skipping the {n} lines that 'line skip' asks "
                "for; check the 'line skip' field",
                src.path,
            )


def read_sources(
    sources: list[DataSource],
    shape: tuple[int, int, int],
    file_dtype: np.dtype,
    sel: Selection,
    out_dtype: np.dtype,
    task: Task,
    name: str,
) -> np.ndarray:
    """Decode ``sources`` (in order) into the selected voxels of a ``shape`` volume stored i-fastest."""
    ascii_like = any(s.encoding in ("ascii", "hex") for s in sources)
    sink_dtype = np.dtype(file_dtype).newbyteorder("=") if ascii_like else np.dtype(file_dtype)
    sink = PlaneSink(shape, sink_dtype, sel, out_dtype)
    total = sum(s.nbytes for s in sources) or 1
    done = 0
    for src in sources:
        enc = src.encoding
        try:
            if enc == "raw":
                _read_raw(src, sink, task, done, total)
            elif enc in ("gzip", "bzip2"):
                _read_compressed(src, sink, task, done, total)
            elif enc in ("ascii", "hex"):
                _read_text(src, sink, np.dtype(file_dtype), task)
            else:  # validated by the callers
                raise UnsupportedFormatError(f"{src.label}: encoding {enc!r} is not supported", src.path)
        except OSError as exc:  # a read that failed (EIO on a bad disk or share): not a damaged file
            if isinstance(exc, VolumeLoadError):
                raise
            raise _read_failed(src, exc) from None
        done += src.nbytes
        task.report(done / total, f"Reading {name}")
    return sink.finish(name, sources[0].path if sources else None)


def _read_failed(src: DataSource, exc: OSError) -> CorruptFileError:
    return CorruptFileError(
        f"{src.label}: reading {src.path} failed ({exc.strerror or exc}); the disk or network share it is on "
        "reported an error: check it, or copy the file elsewhere and open the copy",
        src.path,
    )


def _read_raw(src: DataSource, sink: PlaneSink, task: Task, done: int, total: int) -> None:
    with _open(src) as fh:
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(min(src.offset, size))
        _skip_lines(fh, src.line_skip, src)
        pos = fh.tell()
        if src.byte_skip == -1:
            start = size - src.nbytes
            if start < pos:
                raise SizeMismatchError(
                    f"{src.label}: holds {fmt_int(max(size - pos, 0))} bytes of data but {fmt_int(src.nbytes)} are "
                    "needed (with 'byte skip: -1' the data are the end of the file); the file is truncated or the "
                    "header's sizes or type are wrong",
                    src.path,
                    expected=src.nbytes,
                    actual=max(size - pos, 0),
                )
        else:
            start = pos + src.byte_skip
            if size - start < src.nbytes:
                avail = max(size - start, 0)
                raise SizeMismatchError(
                    f"{src.label}: {fmt_int(src.nbytes)} bytes of data expected after byte {fmt_int(start)}, but "
                    f"the file has only {fmt_int(avail)} there ({fmt_int(size)} bytes in all); the file is "
                    "truncated, or the header's sizes, type or byte skip are wrong",
                    src.path,
                    expected=src.nbytes,
                    actual=avail,
                )
        fh.seek(start)
        left = src.nbytes
        step = max(_CHUNK // sink.plane_bytes, 1) * sink.plane_bytes if sink.plane_bytes else _CHUNK
        while left > 0:
            task.check()
            buf = fh.read(min(step, left))
            if not buf:  # file shrank while reading
                raise SizeMismatchError(
                    f"{src.label}: ended early while reading", src.path, expected=src.nbytes, actual=src.nbytes - left
                )
            sink.feed(buf)
            left -= len(buf)
            task.report((done + src.nbytes - left) / total, f"Reading {src.path.name}")


def _decompressor(kind: str):
    return zlib.decompressobj(zlib.MAX_WBITS | 32) if kind == "gzip" else bz2.BZ2Decompressor()


class _Truncated(Exception):
    """The compressed stream ended before its end-of-stream marker."""


_OUT = 1 << 22  # most decompressed bytes produced per step (bounds memory on decompression bombs)
_PAD = b"\0 \t\r\n"


def _inflate(fh, kind: str):
    """Yield the decompressed bytes of ``fh`` (gzip/zlib or bzip2, concatenated members allowed) in chunks of
    at most ``_OUT`` bytes. Raises :class:`_Truncated` when the data end inside a member."""
    dec = _decompressor(kind)
    buf = b""
    while True:
        if dec is None:  # a member ended: what follows is padding or another member
            if not buf:
                buf = fh.read(1 << 20)
                if not buf:
                    return
            if not buf.strip(_PAD):
                buf = b""
                continue
            dec = _decompressor(kind)
        if kind == "gzip":
            if not buf:
                buf = fh.read(1 << 20)
                if not buf:
                    out = dec.flush()
                    if out:
                        yield out
                    if not dec.eof:
                        raise _Truncated
                    return
            out = dec.decompress(buf, _OUT)
            buf = dec.unconsumed_tail
        else:
            if dec.needs_input:
                if not buf:
                    buf = fh.read(1 << 20)
                    if not buf:
                        raise _Truncated
                out = dec.decompress(buf, _OUT)
                buf = b""
            else:
                out = dec.decompress(b"", _OUT)
        if out:
            yield out
        if dec.eof:
            buf = dec.unused_data + buf
            dec = None


def _read_compressed(src: DataSource, sink: PlaneSink, task: Task, done: int, total: int) -> None:
    kind = src.encoding
    what = "gzip" if kind == "gzip" else "bzip2"
    to_skip = max(src.byte_skip, 0)
    keep_tail = src.byte_skip == -1
    tail: deque[bytes] = deque()
    tail_len = 0
    produced = 0  # decoded bytes after the skip
    with _open(src) as fh:
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(min(src.offset, size))
        _skip_lines(fh, src.line_skip, src)
        start = fh.tell()
        truncated = False
        try:
            for out in _inflate(fh, kind):
                task.check()
                if to_skip:
                    cut = min(to_skip, len(out))
                    out = out[cut:]
                    to_skip -= cut
                    if not out:
                        continue
                produced += len(out)
                if keep_tail:
                    tail.append(out)
                    tail_len += len(out)
                    while tail and tail_len - len(tail[0]) >= src.nbytes:
                        tail_len -= len(tail.popleft())
                else:
                    if produced > src.nbytes:
                        raise SizeMismatchError(
                            f"{src.label}: its {what} data decompress to more than the {fmt_int(src.nbytes)} "
                            "bytes the header describes; if the data sit at the end of a file with its own "
                            "header (e.g. a .nii.gz), add 'byte skip: -1', otherwise fix the sizes or type",
                            src.path,
                            expected=src.nbytes,
                            actual=produced,
                        )
                    sink.feed(out)
                frac = (fh.tell() - start) / max(size - start, 1)
                task.report((done + frac * src.nbytes) / total, f"Decompressing {src.path.name}")
        except _Truncated:
            truncated = True
        except (zlib.error, OSError, ValueError, EOFError) as exc:
            if isinstance(exc, VolumeLoadError):  # our own (size, cancel) errors pass through
                raise
            if isinstance(exc, OSError) and exc.errno is not None:  # the read failed (EIO), not the data
                raise _read_failed(src, exc) from None
            raise CorruptFileError(
                f"{src.label}: its {what} data are damaged ({exc}); the file is corrupt or its "
                "'encoding' field is wrong",
                src.path,
            ) from None
        if truncated:
            raise CorruptFileError(
                f"{src.label}: its {what} data end early (only {fmt_int(produced)} of {fmt_int(src.nbytes)} bytes "
                "could be decompressed); the file is truncated (an interrupted download or copy?)",
                src.path,
            )
    if keep_tail:
        if tail_len < src.nbytes:
            raise SizeMismatchError(
                f"{src.label}: its {what} data decompress to {fmt_int(tail_len)} bytes but {fmt_int(src.nbytes)} are "
                "needed; the file is truncated or the header's sizes or type are wrong",
                src.path,
                expected=src.nbytes,
                actual=tail_len,
            )
        joined = b"".join(tail)
        sink.feed(memoryview(joined)[len(joined) - src.nbytes :])
    elif produced < src.nbytes:
        raise SizeMismatchError(
            f"{src.label}: its {what} data decompress to {fmt_int(produced)} bytes but {fmt_int(src.nbytes)} are "
            "needed; the file is truncated or the header's sizes or type are wrong",
            src.path,
            expected=src.nbytes,
            actual=produced,
        )


def _read_text(src: DataSource, sink: PlaneSink, file_dtype: np.dtype, task: Task) -> None:
    dtype = file_dtype.newbyteorder("=")
    with _open(src) as fh:
        fh.seek(src.offset)
        _skip_lines(fh, src.line_skip, src)
        if src.byte_skip < 0:
            raise CorruptFileError(
                f"{src.label}: 'byte skip: -1' cannot be used with {src.encoding} encoding; remove it", src.path
            )
        fh.seek(src.byte_skip, 1)
        task.check()
        text = fh.read()
    n_values = src.nbytes // dtype.itemsize
    if src.encoding == "hex":
        digits = b"".join(text.split())
        try:
            data = bytes.fromhex(digits.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            raise CorruptFileError(
                f"{src.label}: its hex-encoded data contain characters that are not hex digits; the file is damaged",
                src.path,
            ) from None
        if len(data) != src.nbytes:
            raise SizeMismatchError(
                f"{src.label}: its hex data hold {fmt_int(len(data))} bytes but {fmt_int(src.nbytes)} are needed; "
                "the file is truncated or the header's sizes or type are wrong",
                src.path,
                expected=src.nbytes,
                actual=len(data),
            )
        sink.feed(np.frombuffer(data, dtype=file_dtype).astype(dtype).tobytes())
        return
    tokens = text.replace(b",", b" ").split()
    vals: np.ndarray
    if len(tokens) != n_values:
        raise SizeMismatchError(
            f"{src.label}: its ASCII data hold {fmt_int(len(tokens))} values but {fmt_int(n_values)} are needed; "
            "the file is truncated or the header's sizes are wrong",
            src.path,
            expected=n_values,
            actual=len(tokens),
        )
    task.check()
    try:
        if dtype.kind in "iu":
            try:
                vals = np.array(tokens, dtype=np.uint64 if dtype == np.uint64 else np.int64)
            except (ValueError, OverflowError):
                f = np.array(tokens, dtype=np.float64)
                if not np.all(np.isfinite(f)) or np.any(f != np.round(f)):
                    raise ValueError("non-integer") from None
                vals = f
        else:
            vals = np.array(tokens, dtype=np.float64)
    except (ValueError, OverflowError):
        raise CorruptFileError(
            f"{src.label}: its ASCII data contain text that is not a {'whole ' if dtype.kind in 'iu' else ''}"
            f"number of type {dtype.name}; the file is damaged or its 'type' field is wrong",
            src.path,
        ) from None
    if dtype.kind in "iu":
        info = np.iinfo(dtype)
        if vals.size and (vals.min() < info.min or vals.max() > info.max):
            raise CorruptFileError(
                f"{src.label}: its ASCII values ({vals.min():g}..{vals.max():g}) do not fit the header's type "
                f"{dtype.name}; fix the 'type' field",
                src.path,
            )
        arr = vals.astype(dtype)
    else:
        with np.errstate(over="ignore"):
            arr = vals.astype(dtype)
    sink.feed(arr.tobytes())
