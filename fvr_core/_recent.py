"""A few remembered answers per key (a frame asks for the same transfer function's fit several times)."""

from __future__ import annotations

from typing import TypeVar

K = TypeVar("K")
V = TypeVar("V")

__all__ = ["remember"]


def remember(cache: dict[K, V], key: K, value: V, keep: int = 8) -> dict[K, V]:
    """A new dict with the last ``keep - 1`` entries of ``cache`` and ``key: value`` (replaced whole, so a
    reader on another thread never sees it half updated)."""
    out = dict(cache) if keep > 1 else {}
    out.pop(key, None)  # a remembered key moves to the end
    out[key] = value
    while len(out) > max(keep, 1):
        del out[next(iter(out))]  # the oldest
    return out
