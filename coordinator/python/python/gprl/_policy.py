"""Policies and runs as Python objects, read from a run directory's files (``policy.json``, ``front.json``,
``history.csv``, ``run.json``): what ``gprl train`` writes is the one source, whether the run was started from
Python or from the command line."""

from __future__ import annotations

import csv
import html
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from . import _core
from ._core import GprlError

#: Export languages (``gprl export --lang``).
LANGS = ("python", "c", "rust", "latex")


class Policy:
    """A policy: its formula, its scores, and its program, which :meth:`__call__` runs on the VM the workers run.

    A run's chosen policy (:attr:`Run.policy`, or :func:`gprl.load` of a ``policy.json``) carries its test score;
    a member of the Pareto front (:attr:`Run.front`) carries its training mean.
    """

    def __init__(self, data: dict[str, Any], env: dict[str, Any], *, chosen_file: bool) -> None:
        #: The record as the file holds it (``policy.json``, or a ``front.json`` entry).
        self.data = data
        #: The environment's spec (id, observation names, action space, …) as ``policy.json`` records it.
        self.env = env
        self._is_file = chosen_file
        try:
            if chosen_file:
                self._vm = _core.policy_from_file(json.dumps(data))
            else:
                self._vm = _core.policy_from_bytecode(data["bytecode"], json.dumps(env))
        except KeyError as err:
            raise GprlError(f"not a gprl policy record: no {err}") from None

    # ------------------------------------------------------------------------------------------------------
    # What it is.

    @property
    def id(self) -> int:
        """The policy's id in its run."""
        return int(self.data["id"])

    @property
    def formula(self) -> str:
        """The formula, as ``gprl train`` prints it (over the observation names)."""
        return str(self.data["formula"])

    @property
    def complexity(self) -> int:
        """The complexity objective (nodes of the evolved trees, or effective instructions)."""
        return int(self.data["complexity"])

    @property
    def features(self) -> list[str]:
        """The observation features the policy reads."""
        return list(self.data.get("features", []))

    @property
    def test_mean(self) -> float | None:
        """Mean return on the run's fresh test episodes (the chosen policy only; ``None`` for a front member)."""
        value = self.data.get("test_mean")
        return None if value is None else float(value)

    @property
    def train_mean(self) -> float:
        """Mean return over its training episodes."""
        return float(self.data["train_mean"] if "train_mean" in self.data else self.data["mean"])

    @property
    def env_id(self) -> str:
        """The environment's id."""
        return str(self.env["id"])

    @property
    def obs_names(self) -> list[str]:
        """One name per observation value, in order."""
        return list(self.env["obs_names"])

    @property
    def bytecode(self) -> bytes:
        """The program's bytecode (docs/bytecode.md)."""
        return bytes.fromhex(self.data["bytecode"])

    # ------------------------------------------------------------------------------------------------------
    # Running it.

    def _rows(self, obs: Any) -> tuple[np.ndarray, bool]:
        a = np.asarray(obs, dtype=np.float64)
        n = self._vm.n_inputs
        if a.ndim == 1 and a.shape[0] == n:
            return np.ascontiguousarray(a.reshape(1, n)), True
        if a.ndim == 2 and a.shape[1] == n:
            return np.ascontiguousarray(a), False
        raise ValueError(
            f"{self.env_id} observations have {n} values ({', '.join(self.obs_names)}): give an array of shape "
            f"({n},) or (k, {n}), not {a.shape}"
        )

    def outputs(self, obs: Any) -> np.ndarray:
        """The program's raw outputs (float64) for one observation, shape ``(n_outputs,)``, or a batch ``(k, n)``
        of them, shape ``(k, n_outputs)``."""
        rows, single = self._rows(obs)
        out = np.frombuffer(self._vm.outputs(rows.tobytes()), dtype="<f8").reshape(len(rows), self._vm.n_outputs)
        return out[0].copy() if single else out.copy()

    def __call__(self, obs: Any) -> Any:
        """The action the environment receives for one observation (an ``int`` for a discrete space, a float32
        array for a box, clipped to its bounds), or an array of them for a batch of shape ``(k, n)``."""
        rows, single = self._rows(obs)
        raw = self._vm.actions(rows.tobytes())
        if self._vm.action_kind == "continuous":
            acts = np.frombuffer(raw, dtype="<f4").reshape(len(rows), self._vm.n_outputs).copy()
            return acts[0] if single else acts
        acts = np.frombuffer(raw, dtype="<i8").copy()
        return int(acts[0]) if single else acts

    def sympy(self) -> list:
        """One sympy expression per output, over symbols named after the observations; the protected operators
        (``a / b``, ``exp``, ``log``) and comparisons are ``Piecewise``. ``sympy.lambdify`` of it computes
        :meth:`outputs` (within floating-point rounding: sympy may reorder sums)."""
        from ._sympy import expressions

        return expressions(self.bytecode, self.obs_names)

    def export(self, lang: str = "python", *, check: bool = False, observations: int = 1000) -> str:
        """The policy as a standalone ``python``, ``c`` or ``rust`` function (or its formula as ``latex``): the
        source ``gprl export --lang LANG`` writes. With ``check=True`` the code is run with the installed
        toolchain and every action compared with the VM's, as ``gprl export --check`` does; a mismatch (or no
        toolchain) raises :class:`gprl.GprlError`."""
        if lang not in LANGS:
            raise ValueError(f"lang must be one of {', '.join(LANGS)}, not {lang!r}")
        where = self._where()
        source = _core.export_source(lang, **where)
        if check:
            passed, skipped, report = _core.export_check(lang, source, observations, **where)
            if skipped:
                raise GprlError(f"cannot check the {lang} export: {report}")
            if not passed:
                raise GprlError(f"the {lang} export does not compute the VM's actions: {report}")
        return source

    def _where(self) -> dict[str, Any]:
        if self._is_file:
            return {"json": json.dumps(self.data)}
        return {"member": (self.data["bytecode"], json.dumps(self.env), self.formula)}

    # ------------------------------------------------------------------------------------------------------
    # Showing it.

    def __repr__(self) -> str:
        score = f"test {self.test_mean:.2f}" if self.test_mean is not None else f"train {self.train_mean:.2f}"
        return f"<gprl.Policy #{self.id} {self.env_id} complexity {self.complexity}, {score}: {self.formula}>"

    def _repr_html_(self) -> str:
        score = (
            f"test mean {self.test_mean:.2f}" if self.test_mean is not None else f"training mean {self.train_mean:.2f}"
        )
        return (
            f"<div><b>gprl policy #{self.id}</b> for {html.escape(self.env_id)} — complexity {self.complexity}, "
            f"{score}<pre>{html.escape(self.formula)}</pre></div>"
        )


def _number(text: str) -> Any:
    try:
        value = float(text)
    except ValueError:
        return text
    return int(value) if value.is_integer() and "." not in text and "e" not in text.lower() else value


class Run:
    """A run directory: what ``gprl train`` wrote there."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        #: The run directory.
        self.dir = Path(path)
        policy_file = self.dir / "policy.json"
        if not policy_file.is_file():
            if (self.dir / "checkpoint.json").is_file():
                raise GprlError(
                    f"{self.dir} holds a run that has not finished (no policy.json): continue it with "
                    f"gprl.train(resume={str(self.dir)!r})"
                )
            raise GprlError(f"{self.dir} is not a gprl run directory (no policy.json)")
        data = _read_json(policy_file)
        #: The chosen policy, re-tested on fresh episodes.
        self.policy = Policy(data, data["env"], chosen_file=True)
        front = _read_json(self.dir / "front.json")
        #: The Pareto front (score × complexity), one policy per distinct member.
        self.front = [Policy(entry, data["env"], chosen_file=False) for entry in front["front"]]
        #: ``run.json``: episodes, steps, wall time, evaluator, budget.
        self.info = _read_json(self.dir / "run.json")

    @property
    def history(self) -> list[dict[str, Any]]:
        """``history.csv``: one dict per generation (episodes, best mean, front size, …)."""
        path = self.dir / "history.csv"
        with path.open(newline="") as f:
            return [{k: _number(v) for k, v in row.items()} for row in csv.DictReader(f)]

    def plot(self, ax: Any = None) -> Any:
        """The Pareto front (mean return against complexity) as a matplotlib figure; needs matplotlib
        (``pip install matplotlib``)."""
        try:
            import matplotlib.pyplot as plt
        except ImportError as err:
            raise GprlError("run.plot() needs matplotlib: pip install matplotlib") from err
        if ax is None:
            _, ax = plt.subplots(figsize=(6, 4))
        pts = sorted((p.complexity, p.train_mean) for p in self.front)
        ax.step([c for c, _ in pts], [m for _, m in pts], where="post", marker="o", label="Pareto front")
        ax.scatter(
            [self.policy.complexity], [self.policy.train_mean], s=160, facecolors="none", edgecolors="red",
            label=f"chosen (test {self.policy.test_mean:.2f})",
        )
        ax.set_xlabel("complexity")
        ax.set_ylabel("training mean return")
        ax.set_title(f"{self.policy.env_id}: {self.dir.name}")
        ax.legend()
        return ax.figure

    def __repr__(self) -> str:
        return f"<gprl.Run {self.dir}: {self.policy!r}, front of {len(self.front)}>"


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except OSError as err:
        raise GprlError(f"cannot read {path}: {err}") from None
    except json.JSONDecodeError as err:
        raise GprlError(f"{path} is not JSON: {err}") from None


def load(path: str | os.PathLike[str]) -> Run | Policy:
    """A run directory as a :class:`Run`, or a ``policy.json`` file as its :class:`Policy`."""
    p = Path(path)
    if p.is_dir():
        return Run(p)
    if not p.is_file():
        raise GprlError(f"{p}: no such run directory or policy file")
    data = _read_json(p)
    if "env" not in data or "bytecode" not in data:
        raise GprlError(f"{p} is not a gprl policy file (policy.json)")
    return Policy(data, data["env"], chosen_file=True)
