"""Small text helpers for messages shown to users (shared by the loaders and the viewer)."""

from __future__ import annotations

__all__ = ["ordinal"]


def ordinal(n: int) -> str:
    """``2`` -> ``'2nd'``, ``3`` -> ``'3rd'``, ``11`` -> ``'11th'``."""
    n = int(n)
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"
