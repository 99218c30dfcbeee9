"""Short, bounded version of benchmarks/fuzz_loaders.py: random NRRD headers, raw parameters, damaged files and
hostile paths (FIFOs, sockets, devices, unreadable files, empty paths)
must give a Volume or a VolumeLoadError, nothing else (about 30 s)."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

_PATH = Path(__file__).resolve().parents[3] / "benchmarks" / "fuzz_loaders.py"
_spec = importlib.util.spec_from_file_location("fvr_fuzz_loaders", _PATH)
fuzz = importlib.util.module_from_spec(_spec)
sys.modules["fvr_fuzz_loaders"] = fuzz
_spec.loader.exec_module(fuzz)

COMMON = dict(deadline=None, database=None, suppress_health_check=list(HealthCheck), derandomize=True)


def _vm_bytes() -> int | None:
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    return None


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Iterator[Path]:
    """Seeds built once; the address space is capped (current + 4 GiB) so a runaway allocation fails the test
    with MemoryError instead of exhausting the machine."""
    fuzz.seeds()
    old = None
    try:
        import resource

        vm = _vm_bytes()
        old = resource.getrlimit(resource.RLIMIT_AS)
        if vm is not None and (old[1] == resource.RLIM_INFINITY or old[1] > vm + (4 << 30)):
            resource.setrlimit(resource.RLIMIT_AS, (vm + (4 << 30), old[1]))
        else:
            old = None
    except (ImportError, ValueError, OSError):
        old = None
    yield tmp_path_factory.mktemp("fuzz")
    if old is not None:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, old)


def _run(case, base: Path) -> None:
    try:
        fuzz.run_case(case, base)
    except fuzz.LoaderBug as bug:
        raise AssertionError(f"{bug}\n{case.describe()}") from None


@settings(max_examples=1500, **COMMON)
@given(case=fuzz.nrrd_case())
def test_fuzz_nrrd_headers(base, case) -> None:
    _run(case, base)


@settings(max_examples=1000, **COMMON)
@given(case=fuzz.raw_case())
def test_fuzz_raw_params(base, case) -> None:
    _run(case, base)


@settings(max_examples=1500, **COMMON)
@given(case=fuzz.corrupt_case())
def test_fuzz_damaged_files(base, case) -> None:
    _run(case, base)


@pytest.mark.timeout(600)
@settings(max_examples=300, **COMMON)
@given(case=fuzz.special_case())
def test_fuzz_special_paths(base, case) -> None:
    # FIFOs, sockets, devices, unreadable files and folders, empty paths: the named error, never a hang
    _run(case, base)
