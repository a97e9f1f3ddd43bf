"""The ``gprl-py-worker`` command: join a gprl run as a Python worker.

``gprl-py-worker --coordinator http://HOST:PORT [--procs N] [--token-file F] [--credential-file F] [--tls-ca F]
[--import MODULE ...] [--env ID ...]``. Exit status 0 when the coordinator ends the run, 1 with a message on
stderr when the worker cannot serve it (unknown environment, refused registration, coordinator unreachable), 2
for bad arguments.

``gprl-py-worker --check [--env ID ...] [--import MODULE ...] [--coordinator URL]`` makes every environment the
worker would offer and prints which work (:mod:`gprl_py_worker.check`); exit status 1 if any fails.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from . import __version__, check
from .client import Options, Worker, WorkerError
from .vm import VM_CHOICES, use_rust


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line, checked."""
    parser = argparse.ArgumentParser(
        prog="gprl-py-worker",
        description="Simulate episodes of a gprl run in gymnasium environments (MuJoCo and Box2D included).",
    )
    parser.add_argument(
        "--coordinator", metavar="URL", help="the coordinator, e.g. http://10.0.0.5:50051 (required unless --check)"
    )
    parser.add_argument(
        "--procs",
        type=int,
        default=os.cpu_count() or 1,
        metavar="N",
        help="simulation processes (default: one per core)",
    )
    parser.add_argument("--token-file", type=Path, metavar="FILE", help="a file holding the run's shared token")
    parser.add_argument(
        "--credential-file",
        type=Path,
        metavar="FILE",
        help="a file holding this worker's credential (the line `gprl credential` printed): its identity when the "
        "coordinator verifies results",
    )
    parser.add_argument(
        "--tls-ca", type=Path, metavar="FILE", help="PEM of the authority that signed the coordinator's certificate"
    )
    parser.add_argument(
        "--tls-domain", metavar="NAME", help="name to check the certificate against (default: the URL's host)"
    )
    parser.add_argument(
        "--import",
        dest="imports",
        action="append",
        default=[],
        metavar="MODULE",
        help="import MODULE first (registers third-party gymnasium environments); repeatable",
    )
    parser.add_argument(
        "--env-factory",
        dest="factories",
        action="append",
        default=[],
        metavar="ID=FILE",
        help="register ID from the pickled environment factory in FILE (written by the gprl package's "
        "gprl.train for an environment object); repeatable",
    )
    parser.add_argument(
        "--env",
        dest="envs",
        action="append",
        default=[],
        metavar="ID",
        help="advertise this id instead of the run's; repeatable",
    )
    parser.add_argument(
        "--reconnect-timeout",
        type=float,
        default=300.0,
        metavar="SECONDS",
        help="keep retrying an unreachable coordinator this long (default: 300)",
    )
    parser.add_argument("--name", metavar="NAME", help="the name shown in the coordinator's logs (default: HOST:PID)")
    parser.add_argument(
        "--vm",
        choices=VM_CHOICES,
        default="auto",
        help="which VM runs the policies: the Rust VM of the gprl package (rust), compiled Python functions "
        "(python), or rust where the gprl package is installed (auto, the default)",
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="make every environment this worker would offer (--env, the run's with --coordinator, or those "
        "--import registers; default: the paper's), print which work, exit 1 if any fails",
    )
    parser.add_argument("--version", action="version", version=f"gprl-py-worker {__version__}")
    args = parser.parse_args(argv)
    if args.coordinator is None and not args.check:
        parser.error("the following arguments are required: --coordinator (or --check)")
    if not 1 <= args.procs <= 4096:
        parser.error(f"--procs must be between 1 and 4096, got {args.procs}")
    factories = []
    for text in args.factories:
        env_id, sep, path = text.partition("=")
        if not sep or not env_id or not path:
            parser.error(f"--env-factory takes ID=FILE, got {text!r}")
        factories.append((env_id, path))
    args.factories = factories
    try:
        use_rust(args.vm)
    except ValueError as err:
        parser.error(f"--vm: {err}")
    if not args.reconnect_timeout >= 0:
        parser.error(f"--reconnect-timeout must be a non-negative number of seconds, got {args.reconnect_timeout}")
    return args


def read_token(path: Path, what: str = "token") -> str:
    """The token (or other secret, ``what``) in ``path`` without surrounding whitespace; an empty file is an
    error."""
    try:
        token = path.read_text().strip()
    except OSError as err:
        raise WorkerError(f"cannot read {what} file {path}: {err}") from err
    if not token:
        raise WorkerError(f"{what} file {path} is empty")
    return token


def options(args: argparse.Namespace) -> Options:
    """Worker options from parsed arguments (reading the token and CA files)."""
    opts = Options(
        coordinator=args.coordinator,
        procs=args.procs,
        imports=tuple(args.imports),
        factories=tuple(args.factories),
        envs=tuple(args.envs),
        vm=args.vm,
    )
    opts.reconnect_timeout = args.reconnect_timeout
    if args.token_file is not None:
        opts.token = read_token(args.token_file)
    if args.credential_file is not None:
        opts.credential = read_token(args.credential_file, "credential")
    if args.tls_ca is not None:
        try:
            opts.tls_ca_pem = args.tls_ca.read_bytes()
        except OSError as err:
            raise WorkerError(f"cannot read CA certificate {args.tls_ca}: {err}") from err
    opts.tls_domain = args.tls_domain
    if args.name:
        opts.name = args.name
    return opts


def check_main(args: argparse.Namespace) -> int:
    """``--check``: with ``--coordinator`` and no ``--env``, the environments are the run's (RunInfo)."""
    run_envs = None
    worker = None
    try:
        if args.coordinator is not None and not args.envs:
            worker = Worker(options(args))
            run_envs = worker.run_info
        return check.run_check(args.envs, args.imports, sys.stdout, run_envs)
    except WorkerError as err:
        print(f"gprl-py-worker: error: {err}", file=sys.stderr)
        return 1
    finally:
        if worker is not None:
            worker.close()


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the worker; returns the exit status."""
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="gprl-py-worker: %(message)s", stream=sys.stderr)
    if args.check:
        return check_main(args)
    worker = None
    try:
        opts = options(args)
        print(
            f"gprl-py-worker: connecting to {opts.coordinator} with {opts.procs} process(es) as {opts.name}",
            file=sys.stderr,
        )
        worker = Worker(opts)
        results = worker.run()
    except WorkerError as err:
        print(f"gprl-py-worker: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("gprl-py-worker: interrupted", file=sys.stderr)
        return 130
    finally:
        if worker is not None:
            worker.close()
    print(f"gprl-py-worker: run over; returned {results} results in {worker.sessions} session(s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
