#!/usr/bin/env bash
# Builds the Python package gprl (coordinator/python: its Rust core with maturin, in this workspace's target/)
# into .venv and runs its pytest suite. `./test` runs it after the Rust tests; scripts/setup-python.sh has made
# .venv (with coordinator/python/requirements.txt: maturin, cloudpickle, sympy).
set -euo pipefail
cd "$(dirname "$0")/.."
# maturin, the build backend, runs from .venv/bin.
PATH="$PWD/.venv/bin:$PATH" .venv/bin/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation \
  --force-reinstall \
  ./coordinator/python
exec .venv/bin/python -m pytest -q coordinator/python/tests "$@"
