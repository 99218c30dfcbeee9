"""Keep third-party output off the user's terminal while a file is read.

SimpleITK (MetaIO, GDCM) writes to the C ``stderr`` (file descriptor 2) and nibabel logs to its own stream
handler; both are captured here so that the readers can fold what matters into their one-line errors and
:class:`VolumeLoadWarning` texts.
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager

#: one redirection at a time: two threads redirecting fd 2 at once could restore it to the other's file
_redirect_lock = threading.RLock()


class Captured:
    """What was written while a :func:`native_stderr` or :func:`nibabel_log` block ran (``text``, ``lines``)."""

    def __init__(self) -> None:
        self.text = ""

    @property
    def lines(self) -> list[str]:
        """Non-empty lines, stripped, in order."""
        return [ln.strip() for ln in self.text.splitlines() if ln.strip()]


def _flush_python_stderr() -> None:
    try:
        sys.stderr.flush()
    except (AttributeError, OSError, ValueError):  # no stderr (pythonw) or a closed one
        pass


@contextmanager
def native_stderr() -> Iterator[Captured]:
    """Redirect file descriptor 2 into a temporary file while the block runs; the text is in ``.text`` after.

    SimpleITK's warning display is switched off meanwhile. The descriptor is restored in every case; when it
    cannot be redirected (no descriptor 2), the block runs uncaptured.
    """
    with _redirect_lock:
        with _native_stderr() as cap:
            yield cap


@contextmanager
def _native_stderr() -> Iterator[Captured]:
    cap = Captured()
    sitk_display = _sitk_warnings(False)
    saved = tmp = None
    try:
        try:
            _flush_python_stderr()
            saved = os.dup(2)
            tmp = tempfile.TemporaryFile()
            os.dup2(tmp.fileno(), 2)
        except OSError:
            if saved is not None:
                os.close(saved)
            saved = None
        try:
            yield cap
        finally:
            if saved is not None:
                _flush_python_stderr()
                os.dup2(saved, 2)
                os.close(saved)
            if tmp is not None:
                try:
                    tmp.seek(0)
                    cap.text = tmp.read(1 << 16).decode("utf-8", "replace")
                finally:
                    tmp.close()
    finally:
        if sitk_display is not None:
            _sitk_warnings(sitk_display)


def _sitk_warnings(on: bool) -> bool | None:
    """Set SimpleITK's global warning display; returns the previous state (None without SimpleITK)."""
    try:
        import SimpleITK as sitk

        po = sitk.ProcessObject
        before = bool(po.GetGlobalWarningDisplay())
        po.SetGlobalWarningDisplay(on)
        return before
    except (ImportError, AttributeError, RuntimeError):
        return None


class _ListHandler(logging.Handler):
    def __init__(self, cap: Captured) -> None:
        super().__init__(logging.DEBUG)
        self.cap = cap

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.cap.text += record.getMessage() + "\n"
        except Exception:
            pass


@contextmanager
def nibabel_log() -> Iterator[Captured]:
    """Collect nibabel's header-check messages (``sizeof_hdr should be 348 ...``) instead of printing them."""
    cap = Captured()
    logger = logging.getLogger("nibabel.global")
    handlers, propagate = list(logger.handlers), logger.propagate
    handler = _ListHandler(cap)
    for h in handlers:
        logger.removeHandler(h)
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield cap
    finally:
        logger.removeHandler(handler)
        for h in handlers:
            logger.addHandler(h)
        logger.propagate = propagate
