"""The ``gprl`` command that comes with the package: the Rust CLI itself, run in this process."""

from __future__ import annotations

import sys

from . import _core


def main() -> None:
    """Runs ``gprl`` with this process's arguments and exits with its status."""
    sys.exit(_core.cli_main(["gprl", *sys.argv[1:]]))
