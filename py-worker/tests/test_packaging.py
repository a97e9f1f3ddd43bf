"""pyproject.toml pins exactly what requirements.txt pins (the single pin list), asks for gymnasium's MuJoCo and
Box2D extras, and the package's console script points at the CLI."""

from __future__ import annotations

import re

import tomllib
from conftest import REPO

PY_WORKER = REPO / "py-worker"


def pins(lines, extras=None):
    """``{name: version}`` of ``name[extras]==version`` lines; the extras of each go into ``extras``."""
    out = {}
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if line:
            name, extra, version = re.fullmatch(r"([A-Za-z0-9_.\-]+)(?:\[([^\]]*)\])?==([^\s;]+)", line).groups()
            out[name.lower()] = version
            if extras is not None and extra:
                extras[name.lower()] = {e.strip() for e in extra.split(",")}
    return out


def test_pyproject_pins_the_requirements():
    project = tomllib.loads((PY_WORKER / "pyproject.toml").read_text())["project"]
    required = pins((PY_WORKER / "requirements.txt").read_text().splitlines())
    extras = {}
    declared = pins(project["dependencies"] + project["optional-dependencies"]["test"], extras)
    assert declared == required
    # What gymnasium itself says its MuJoCo and Box2D environments import comes along (tests/test_install.py
    # checks that the result runs).
    assert {"mujoco", "box2d"} <= extras.get("gymnasium", set())
    assert project["scripts"]["gprl-py-worker"] == "gprl_py_worker.cli:main"
