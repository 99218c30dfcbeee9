"""ColumnLayout: the cell count the memory plans use equals the layout's own; the build's page mapping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fvr_core.spectra import ColumnLayout


@pytest.mark.parametrize("grid", [(600, 600, 320), (37, 21, 9), (16, 3, 2), (17, 19, 23), (350, 350, 321)])
@pytest.mark.parametrize("band", [math.inf, 0.9, 0.87, 0.86, 0.75, 0.5])
@pytest.mark.parametrize("half", [False, True])
def test_count_cells_is_the_layouts_cell_count(grid, band, half):
    """The closed form (whole cube) and the extents (spheres) both match ``make`` (which the GUI must not
    call while the user edits the spectra's settings: 0.1 s on a CT's grid)."""
    assert ColumnLayout.count_cells(grid, 6, band, half) == ColumnLayout.make(grid, 6, band, half).n_cells


def test_mapping_a_fresh_array_does_not_wait_for_the_kernel_lock() -> None:
    """The build maps its spectra's pages while frames render: it must not hold (or wait for) the kernel lock
    that every render takes. Here the lock is held throughout, and the pages are mapped all the same; a
    cancel between chunks is answered."""
    import threading

    from fvr_core._memory import fresh_zeros
    from fvr_core.spectra import Cancelled, _map_pages, kernel_lock

    arr = fresh_zeros((3, 5 << 20), np.complex64)  # 120 MiB: 8 chunks of 16 MiB, the last one short
    reports: list[float] = []
    done = threading.Event()

    def run() -> None:
        _map_pages(arr, lambda: False, reports.append, threads=3)
        done.set()

    with kernel_lock:
        worker = threading.Thread(target=run)
        worker.start()
        assert done.wait(60), "mapping the pages waited for the kernel lock"
    worker.join()
    assert not arr.any()  # mapped, still zero
    assert len(reports) == 8 and reports == sorted(reports) and reports[-1] == 1.0
    calls: list[int] = []
    with pytest.raises(Cancelled):
        _map_pages(fresh_zeros((4 << 20,), np.float64), lambda: calls.append(1) or len(calls) > 1)
    assert len(calls) == 2
