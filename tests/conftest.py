"""Shared test configuration; the real-data helpers live in ``fvr_testdata.py`` (import it, not conftest)."""
