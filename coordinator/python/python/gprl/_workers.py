"""Python worker processes (``gprl-py-worker``, shipped inside this package) started for a coordinator: what
``gprl.train(env, workers=N)`` uses for environments that are not native, and what a user calls on other
machines (a Slurm step, a Ray task) to join a run started with ``listen=``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path


class Workers:
    """Running ``gprl-py-worker`` processes; :meth:`close` ends them (``with`` does too)."""

    def __init__(self, procs: list[subprocess.Popen], logs: list[Path]) -> None:
        #: The worker processes.
        self.procs = procs
        self._logs = logs

    def failed(self) -> str | None:
        """The last lines of a worker's log when every worker has exited with an error (the run can then get no
        episodes), else ``None``."""
        codes = [p.poll() for p in self.procs]
        if not codes or any(c is None or c == 0 for c in codes):
            return None
        return self.log_tail()

    def log_tail(self, lines: int = 12) -> str:
        """The last ``lines`` lines of the first worker's log."""
        try:
            text = self._logs[0].read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def close(self, wait: float = 10.0) -> None:
        """Waits up to ``wait`` seconds for the workers to end (they do once the coordinator ends the run), then
        stops those left: SIGINT, then SIGKILL."""
        for p in self.procs:
            try:
                p.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                p.send_signal(signal.SIGINT)
        for p in self.procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close(wait=0 if exc[0] is not None else 10.0)


def start_workers(
    coordinator: str,
    procs: int | None = None,
    *,
    token_file: str | os.PathLike[str] | None = None,
    imports: Sequence[str] = (),
    factories: Sequence[tuple[str, str]] = (),
    processes: int = 1,
    name: str | None = None,
    log_dir: str | os.PathLike[str] | None = None,
) -> Workers:
    """Starts ``processes`` ``gprl-py-worker`` processes, each with ``procs`` simulation processes (default: one
    per core), connecting to ``coordinator`` (``http://HOST:PORT``). ``imports`` are modules that register
    gymnasium environments; ``factories`` ``(id, file)`` pairs of pickled environment factories. Their output
    goes to files in ``log_dir`` (a temporary directory by default)."""
    logs_at = Path(log_dir) if log_dir is not None else Path(tempfile.mkdtemp(prefix="gprl-workers-"))
    command = [sys.executable, "-m", "gprl_py_worker", "--coordinator", coordinator]
    if procs is not None:
        command += ["--procs", str(procs)]
    if token_file is not None:
        command += ["--token-file", str(token_file)]
    for m in imports:
        command += ["--import", m]
    for env_id, path in factories:
        command += ["--env-factory", f"{env_id}={path}"]
    # The workers import what this process can: its sys.path (a notebook's directory, a test's) goes with them.
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    started, logs = [], []
    for i in range(processes):
        log = logs_at / f"worker-{i}.log"
        with log.open("wb") as out:
            args = [*command, "--name", f"{name or 'gprl-python'}-{i}"]
            started.append(subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, env=env))
        logs.append(log)
    return Workers(started, logs)
