"""ColumnLayout: the cell count the memory plans use equals the layout's own."""

from __future__ import annotations

import math

import pytest

from fvr_core.spectra import ColumnLayout


@pytest.mark.parametrize("grid", [(600, 600, 320), (37, 21, 9), (16, 3, 2), (17, 19, 23), (350, 350, 321)])
@pytest.mark.parametrize("band", [math.inf, 0.9, 0.87, 0.86, 0.75, 0.5])
@pytest.mark.parametrize("half", [False, True])
def test_count_cells_is_the_layouts_cell_count(grid, band, half):
    """The closed form (whole cube) and the extents (spheres) both match ``make`` (which the GUI must not
    call while the user edits the spectra's settings: 0.1 s on a CT's grid)."""
    assert ColumnLayout.count_cells(grid, 6, band, half) == ColumnLayout.make(grid, 6, band, half).n_cells
