"""Shared test configuration; the real-data helpers live in ``fvr_testdata.py`` (import it, not conftest).

The spectra cache (``fvr_core.cache``) of everything the tests start goes to a folder of this test session,
never the user's cache: set here, before any test imports the package, and removed at the end.
"""

import os
import shutil
import tempfile

_CACHE = tempfile.mkdtemp(prefix="fvr-test-cache-")
os.environ["FVR_CACHE_DIR"] = _CACHE
_CONFIG = tempfile.mkdtemp(prefix="fvr-test-config-")  # the user's presets file (app.presets) likewise
os.environ["FVR_CONFIG_DIR"] = _CONFIG


def pytest_sessionfinish(session, exitstatus):  # noqa: ARG001 - pytest's hook signature
    shutil.rmtree(_CACHE, ignore_errors=True)
    shutil.rmtree(_CONFIG, ignore_errors=True)
