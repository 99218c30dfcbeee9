"""Small text helpers for messages shown to users (shared by the loaders and the viewer)."""

from __future__ import annotations

import contextlib
import sys
import warnings
from collections.abc import Iterator
from typing import TextIO

__all__ = ["ordinal", "one_line_warnings"]


@contextlib.contextmanager
def one_line_warnings(program: str) -> Iterator[None]:
    """Show every Python warning raised inside as one line on stderr, ``PROGRAM: warning: message``, without
    the file, line and source line Python adds (a command-line user cannot act on those)."""
    previous = warnings.showwarning

    def show(
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        file: TextIO | None = None,
        line: str | None = None,
    ) -> None:
        text = " ".join(str(message).split()) or category.__name__
        try:
            print(f"{program}: warning: {text}", file=file or sys.stderr)
        except OSError:
            pass  # a closed stderr: nowhere to tell

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = previous


def ordinal(n: int) -> str:
    """``2`` -> ``'2nd'``, ``3`` -> ``'3rd'``, ``11`` -> ``'11th'``."""
    n = int(n)
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"
