"""pyproject.toml pins exactly what requirements.txt pins (the single pin list), and the package's console
script points at the CLI."""

from __future__ import annotations

import re

import tomllib
from conftest import REPO

PY_WORKER = REPO / "py-worker"


def pins(lines):
    out = {}
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if line:
            name, version = re.fullmatch(r"([A-Za-z0-9_.\-]+)==([^\s;]+)", line).groups()
            out[name.lower()] = version
    return out


def test_pyproject_pins_the_requirements():
    project = tomllib.loads((PY_WORKER / "pyproject.toml").read_text())["project"]
    required = pins((PY_WORKER / "requirements.txt").read_text().splitlines())
    declared = pins(project["dependencies"] + project["optional-dependencies"]["test"])
    assert declared == required
    assert project["scripts"]["gprl-py-worker"] == "gprl_py_worker.cli:main"
