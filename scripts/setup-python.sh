#!/usr/bin/env bash
# Creates (or refreshes) the project's Python virtual environment in .venv with the pinned requirements of the
# Python worker, and installs the worker itself. Idempotent: does nothing when .venv already matches the pins and the sources.
set -euo pipefail
cd "$(dirname "$0")/.."
python="${PYTHON:-python3}"
stamp=.venv/.gprl-requirements
# The stamp covers the pins and the worker's own sources, so an edited worker is reinstalled.
want="$(cat py-worker/requirements.txt coordinator/python/requirements.txt py-worker/pyproject.toml $(find py-worker/gprl_py_worker -name '*.py' | sort) \
  | sha256sum | cut -d' ' -f1)"
if [ -x .venv/bin/python ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
[ -x .venv/bin/python ] || "$python" -m venv .venv
.venv/bin/pip install --quiet --disable-pip-version-check -r py-worker/requirements.txt \
  -r coordinator/python/requirements.txt
.venv/bin/pip install --quiet --disable-pip-version-check --no-deps --force-reinstall ./py-worker
echo "$want" > "$stamp"
