"""Smoke test of benchmarks/bench_gui.py: a short run on the small phantom (keeps the benchmark from rotting)."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.gui
BENCH_DIR = Path(__file__).resolve().parents[2] / "benchmarks"


def test_bench_gui_smoke(qapp, tmp_path, capsys) -> None:
    sys.path.insert(0, str(BENCH_DIR))
    try:
        bench = importlib.import_module("bench_gui")
    finally:
        sys.path.remove(str(BENCH_DIR))
    out = tmp_path / "bench.json"
    assert bench.main(["--smoke", "--seconds", "0.5", "--size", "128", "--navigator", "--json", str(out)]) == 0
    results = json.loads(out.read_text())
    for key in ("stall_ms", "slider_fps", "rotation_fps", "slider_final_latency_ms", "rotation_final_latency_ms"):
        assert results[key] == results[key]  # a number, not NaN
    assert results["slider_fps"] > 0 and results["rotation_fps"] > 0
    pane = results["phases"]["rotation in the 3-D pane"]  # with the 3-D pane open, and a drag in it
    assert results["navigator"] and pane["fps"] > 0 and pane["surface_builds"] >= 1
    assert pane["pane_renders"] >= 1 and 0 < pane["pane_render_ms"][0] <= pane["pane_render_ms"][1]  # its frames
    assert "GUI longest stall" in capsys.readouterr().out
