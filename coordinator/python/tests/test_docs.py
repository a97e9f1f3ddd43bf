"""docs/python.md's examples, run in order in one namespace in an empty directory, and the example script."""

from __future__ import annotations

import os
import re
import subprocess
import sys

from conftest import ROOT


def test_the_examples_of_docs_python_md_run(tmp_path, monkeypatch):
    text = (ROOT / "docs" / "python.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 5
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for i, block in enumerate(blocks):
        exec(compile(block, f"docs/python.md block {i + 1}", "exec"), namespace)
    assert (tmp_path / "runs" / "cartpole" / "policy.json").is_file()


def test_the_custom_environment_example_trains_end_to_end(tmp_path):
    script = ROOT / "coordinator" / "python" / "examples" / "custom_env.py"
    out = subprocess.run(
        [sys.executable, str(script), "--generations", "3", "--out", str(tmp_path / "run")],
        check=True, capture_output=True, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    ).stdout
    assert "test mean" in out and (tmp_path / "run" / "policy.json").is_file()
