"""FFT-friendly sizes."""

from __future__ import annotations


def next_fast_size(n: int) -> int:
    """Smallest m >= n whose prime factors are all in {2, 3, 5, 7} (sizes FFTW handles fastest)."""
    n = max(int(n), 1)
    while True:
        m = n
        for p in (2, 3, 5, 7):
            while m % p == 0:
                m //= p
        if m == 1:
            return n
        n += 1


def next_fast_even_size(n: int) -> int:
    """Like :func:`next_fast_size` but even (images keep a symmetric centre)."""
    m = next_fast_size(n)
    while m % 2:
        m = next_fast_size(m + 1)
    return m
