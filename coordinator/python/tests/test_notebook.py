"""In Jupyter, a run's progress is one output that updates, not a line per generation (a real kernel, run with
nbclient as `jupyter nbconvert --execute` runs a notebook)."""

from __future__ import annotations

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")


def test_a_notebook_shows_one_updating_status_line(tmp_path):
    cell = (
        "import gprl\n"
        f"run = gprl.train('CartPole-v1', generations=40, out={str(tmp_path / 'run')!r})\n"
        "print('chosen', run.policy.complexity)\n"
    )
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(cell)])
    nbclient.NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = nb.cells[0].outputs
    status = [o for o in outputs if o.output_type == "display_data"]
    assert len(status) == 1, f"one status output, updated in place: {outputs}"
    assert status[0].data["text/plain"].startswith("gen 40/40"), "it shows the last generation"
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "gen 1/40" not in text and text.count("\ngen ") == 0, "no line per generation"
    assert "chosen policy #" in text and "chosen " in text, "the command's summary is in the cell"
