#!/usr/bin/env bash
# Creates (or refreshes) the project's Python virtual environment in .venv with the pinned requirements of the
# Python worker, and installs the worker itself. Idempotent: does nothing when .venv already matches the pins.
set -euo pipefail
cd "$(dirname "$0")/.."
python="${PYTHON:-python3}"
stamp=.venv/.gprl-requirements
want="$(cat py-worker/requirements.txt py-worker/pyproject.toml 2>/dev/null | sha256sum | cut -d' ' -f1)"
if [ -x .venv/bin/python ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
[ -x .venv/bin/python ] || "$python" -m venv .venv
.venv/bin/pip install --quiet --disable-pip-version-check -r py-worker/requirements.txt
.venv/bin/pip install --quiet --disable-pip-version-check --no-deps ./py-worker
echo "$want" > "$stamp"
