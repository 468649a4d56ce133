"""Helpers shared by several test files (no tests here); see ``tests/conftest.py``."""

from __future__ import annotations

import importlib.util

import pytest

#: Whether the optional plotting dependency is installed.
HAS_MPL = importlib.util.find_spec("matplotlib") is not None
#: Skip a test that draws figures when matplotlib is missing.
needs_mpl = pytest.mark.skipif(not HAS_MPL, reason="matplotlib not installed (pip install sqp_tube[plot])")
