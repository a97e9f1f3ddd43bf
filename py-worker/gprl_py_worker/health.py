"""``python -m gprl_py_worker.health``: asks a gprl coordinator's gRPC health service whether it is serving.

The Python worker's container image runs this as its health check (the Rust images ship ``gprl-health``, which
behaves the same): exit 0 when ``grpc.health.v1.Health/Check`` reports the service as ``SERVING``, 1 otherwise
with the reason on stderr, 2 for bad arguments. ``--of-worker`` probes the coordinator that this container's
worker was started with (its ``--coordinator``, ``--tls-ca`` and ``--tls-domain``, read from ``/proc``), so the
image's health check needs no second copy of the URL.

grpcio carries no health stubs (they are the separate ``grpcio-health-checking`` package), and the two messages
are one field each, so they are encoded here by hand: ``HealthCheckRequest{string service = 1}`` and
``HealthCheckResponse{ServingStatus status = 1}``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import grpc

from .client import Options, WorkerError, channel_for

#: The service name the coordinator reports.
DEFAULT_SERVICE = "gprl.v1.Coordinator"
#: ``grpc.health.v1.HealthCheckResponse.ServingStatus`` names by number.
STATUS_NAMES = {0: "UNKNOWN", 1: "SERVING", 2: "NOT_SERVING", 3: "SERVICE_UNKNOWN"}
METHOD = "/grpc.health.v1.Health/Check"


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte = n & 0x7F
        n >>= 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def encode_request(service: str) -> bytes:
    """``HealthCheckRequest{service}`` on the wire (field 1, length-delimited; empty is omitted)."""
    data = service.encode()
    return b"\x0a" + _varint(len(data)) + data if data else b""


def decode_status(data: bytes) -> int:
    """The ``status`` of a ``HealthCheckResponse`` (0 when absent), skipping any field a newer server adds."""
    status, i = 0, 0

    def varint() -> int:
        nonlocal i
        value, shift = 0, 0
        while True:
            if i >= len(data):
                raise ValueError("truncated health response")
            byte = data[i]
            i += 1
            value |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                return value

    while i < len(data):
        key = varint()
        field, wire = key >> 3, key & 7
        if wire == 0:
            value = varint()
            if field == 1:
                status = value
        elif wire == 2:
            length = varint()  # read before adding: `i += varint()` would add to the i from before the read
            i += length
        elif wire == 1:
            i += 8
        elif wire == 5:
            i += 4
        else:
            raise ValueError(f"unexpected wire type {wire} in health response")
    return status


@dataclass(frozen=True)
class Target:
    """What to probe."""

    url: str
    tls_ca: Path | None = None
    tls_domain: str | None = None


def _flag(argv: Sequence[str], flag: str) -> str | None:
    found = None
    for i, word in enumerate(argv):
        if word == flag and i + 1 < len(argv):
            found = argv[i + 1]
        elif word.startswith(flag + "="):
            found = word[len(flag) + 1 :]
    return found


def target_in_argv(argv: Sequence[str]) -> Target | None:
    """The coordinator a worker's command line points at, if it has ``--coordinator``."""
    url = _flag(argv, "--coordinator")
    if url is None:
        return None
    ca = _flag(argv, "--tls-ca")
    return Target(url, Path(ca) if ca else None, _flag(argv, "--tls-domain"))


def worker_target(proc_root: Path = Path("/proc")) -> Target:
    """The coordinator of the first process (PID 1 first, then by PID) started with ``--coordinator``."""
    pids = sorted((int(p.name) for p in proc_root.iterdir() if p.name.isdigit()), key=lambda p: (p != 1, p))
    for pid in pids:
        try:
            raw = (proc_root / str(pid) / "cmdline").read_bytes()
        except OSError:
            continue  # gone already, or not ours to read
        target = target_in_argv([w.decode(errors="replace") for w in raw.split(b"\0") if w])
        if target is not None:
            return target
    raise WorkerError(f"no process under {proc_root} was started with --coordinator (is the worker running here?)")


def check(target: Target, service: str = DEFAULT_SERVICE, timeout: float = 3.0) -> None:
    """Returns when ``service`` is serving; raises :class:`WorkerError` saying why not otherwise."""
    opts = Options(coordinator=target.url, tls_domain=target.tls_domain)
    if target.tls_ca is not None:
        try:
            opts.tls_ca_pem = target.tls_ca.read_bytes()
        except OSError as err:
            raise WorkerError(f"cannot read {target.tls_ca}: {err}") from err
    channel = channel_for(opts)
    try:
        call = channel.unary_unary(METHOD, request_serializer=None, response_deserializer=None)
        try:
            answer = call(encode_request(service), timeout=timeout)
        except grpc.RpcError as err:
            raise WorkerError(f"{target.url} answered {err.code().name}: {err.details()}") from err
    finally:
        channel.close()
    status = decode_status(answer)
    if status != 1:
        raise WorkerError(f"{target.url} reports {service} as {STATUS_NAMES.get(status, status)}")


def main(argv: Sequence[str] | None = None) -> int:
    """The command; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m gprl_py_worker.health",
        description="Check a gprl coordinator's gRPC health service; exit 0 when it is serving, 1 otherwise.",
    )
    parser.add_argument("url", nargs="?", help="the coordinator, e.g. http://127.0.0.1:50051")
    parser.add_argument("--service", default=DEFAULT_SERVICE, help=f"the service asked about (default {DEFAULT_SERVICE})")
    parser.add_argument("--timeout", type=float, default=3.0, metavar="SECONDS", help="deadline of the call")
    parser.add_argument("--tls-ca", type=Path, metavar="FILE", help="PEM of the authority for an https:// URL")
    parser.add_argument("--tls-domain", metavar="NAME", help="name to check the certificate against")
    parser.add_argument(
        "--of-worker",
        action="store_true",
        help="probe the coordinator of the worker running in this container (read from /proc)",
    )
    args = parser.parse_args(argv)
    if args.of_worker == (args.url is not None) or (args.of_worker and (args.tls_ca or args.tls_domain)):
        parser.error("give either a URL (with --tls-ca/--tls-domain as needed) or --of-worker")
    try:
        target = worker_target() if args.of_worker else Target(args.url, args.tls_ca, args.tls_domain)
        check(target, args.service, args.timeout)
    except WorkerError as err:
        print(f"gprl-health: {err}", file=sys.stderr)
        return 1
    print(f"{target.url} is serving {args.service}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
