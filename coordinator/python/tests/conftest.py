"""Shared helpers of the gprl package's tests: the `gprl` binary to compare with, small environments."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(Path(__file__).parent))


def gprl_binary() -> str:
    """The cargo-built `gprl` when the workspace has one (what `gprl train` is), else the package's entry point."""
    built = ROOT / "target" / "release" / "gprl"
    if os.environ.get("GPRL_BIN"):
        return os.environ["GPRL_BIN"]
    if built.is_file():
        return str(built)
    found = shutil.which("gprl")
    if found is None:
        pytest.skip("no gprl binary")
    return found


@pytest.fixture
def gprl_bin() -> str:
    return gprl_binary()
