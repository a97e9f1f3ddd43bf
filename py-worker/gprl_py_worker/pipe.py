"""``python -m gprl_py_worker.pipe``: one simulation process that a coordinator started itself (``gprl train
--python-workers N``, and ``gprl.train`` for a Python environment), served over its stdin and stdout instead of
gRPC: no port, no token, and no worker process between the coordinator and the simulation.

Every message, both ways, is a little-endian u32 length, then that many bytes of one ``gprl.v1`` protobuf
message (the Work stream's own messages, so the coordinator reads them with the code it reads gRPC with):

1. the coordinator sends a ``RunInfoResponse``: the run's environments;
2. this process answers with a ``RegisterRequest``: their specs and one slot; where it can make none of them,
   only ``unavailable_envs`` with why, and it exits 1;
3. the coordinator sends ``WorkResponse`` messages (jobs, and each program's bytes the first time it leases it);
   this process sends ``WorkRequest`` messages with the results, in the order of the jobs: one for every
   :data:`RESULTS_PER_MESSAGE` finished jobs, and one for what is left when a message's jobs are all done;
4. the end of its stdin, or a ``WorkResponse`` with ``shutdown``, ends it with exit 0.

The protocol's bytes go out on a duplicate of the original stdout, and file descriptor 1 is pointed at stderr
before anything else runs, so an environment that prints cannot corrupt them. SIGINT is ignored: the coordinator
ends this process by closing its stdin, after the run checkpointed.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import struct
import sys
from typing import BinaryIO

from . import spec
from ._proto import gprl_pb2 as pb
from .pool import import_modules
from .simulator import Job, Simulator
from .vm import VM_CHOICES, use_rust
from .wire import ProgramStore, WorkerError, choose_envs, env_info_to_wire, job_from_wire, result_to_wire

#: Largest message either side accepts (the gRPC limit).
MAX_MESSAGE_BYTES = 64 * 1024 * 1024

_LENGTH = struct.Struct("<I")

#: Results gathered into one message: as many as the coordinator waits for before it leases more jobs
#: (``REFILL`` in ``coordinator/src/service/pipe.rs``). It keeps only the running job and the next in the pipe,
#: so each result goes at once: a result held back would leave this process without a job to run next.
RESULTS_PER_MESSAGE = 1


class PipeError(RuntimeError):
    """The coordinator's side of the pipe broke the protocol."""


def read_message(reader: BinaryIO) -> bytes | None:
    """The next message's bytes, or ``None`` at the end of the stream (between messages)."""
    head = reader.read(_LENGTH.size)
    if not head:
        return None
    if len(head) < _LENGTH.size:
        raise PipeError(f"the stream ended inside a message's length ({len(head)} of {_LENGTH.size} bytes)")
    (n,) = _LENGTH.unpack(head)
    if n > MAX_MESSAGE_BYTES:
        raise PipeError(f"a message of {n} bytes, more than the {MAX_MESSAGE_BYTES} allowed")
    body = reader.read(n)
    if len(body) < n:
        raise PipeError(f"the stream ended inside a message ({len(body)} of {n} bytes)")
    return body


def write_message(writer: BinaryIO, message: object) -> None:
    """Writes one protobuf message with its length, and flushes it."""
    data = message.SerializeToString()  # type: ignore[attr-defined]
    writer.write(_LENGTH.pack(len(data)) + data)
    writer.flush()


def _register(
    name: str, infos: list[spec.EnvInfo], unavailable: list[tuple[str, str]]
) -> pb.RegisterRequest:
    return pb.RegisterRequest(
        protocol_version=pb.PROTOCOL_VERSION_CURRENT,
        kind=pb.WORKER_KIND_PYTHON,
        name=name,
        slots=1,
        envs=[env_info_to_wire(i) for i in infos],
        unavailable_envs=[pb.EnvFailure(id=i, error=e) for i, e in unavailable],
    )


def serve(
    reader: BinaryIO,
    writer: BinaryIO,
    imports: list[str] = (),  # type: ignore[assignment]
    factories: list[tuple[str, str]] = (),  # type: ignore[assignment]
    name: str = "",
    vm: str = "auto",
) -> int:
    """Serves the coordinator on ``reader``/``writer`` until it ends the run; returns the exit status. ``vm`` is
    the :class:`~gprl_py_worker.simulator.Simulator`'s."""
    first = read_message(reader)
    if first is None:
        return 0
    run = pb.RunInfoResponse.FromString(first)
    wanted = list(dict.fromkeys(ref.id for ref in run.envs))
    name = name or f"{socket.gethostname()}:{os.getpid()}"
    try:
        import_modules(imports, factories)
        env_ids = choose_envs(run.envs)
    except WorkerError as err:
        write_message(writer, _register(name, [], [(i, str(err)) for i in wanted]))
        return 1
    except Exception as err:  # any failure of a user's module: the coordinator names it, in one line
        why = f"--import failed: {type(err).__name__}: {err}"
        write_message(writer, _register(name, [], [(i, why) for i in wanted]))
        return 1
    infos, unavailable = [], []
    for env_id in env_ids:
        try:
            infos.append(spec.probe(env_id))
        except spec.EnvUnavailable as err:
            unavailable.append((env_id, str(err)))
    write_message(writer, _register(name, infos, unavailable))
    if not infos:
        return 1
    served = {(i.id, i.implementation, i.version) for i in infos}
    sim = Simulator(vm=vm)
    store = ProgramStore()
    try:
        while True:
            data = read_message(reader)
            if data is None:
                return 0
            response = pb.WorkResponse.FromString(data)
            if response.shutdown:
                return 0
            for program in response.programs:
                store.insert(program.hash, bytes(program.bytecode))
            done = []
            for job in response.jobs:
                item = job_from_wire(job, response, store, served)
                result = sim.run(item) if isinstance(item, Job) else item
                done.append(result_to_wire(result))
                if len(done) == RESULTS_PER_MESSAGE:
                    write_message(writer, pb.WorkRequest(results=done))
                    done = []
            if done:
                write_message(writer, pb.WorkRequest(results=done))
    finally:
        sim.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m gprl_py_worker.pipe",
        description="A simulation process fed by the coordinator that started it, over stdin and stdout.",
    )
    ap.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE")
    ap.add_argument("--env-factory", dest="factories", action="append", default=[], metavar="ID=FILE")
    ap.add_argument("--path", action="append", default=[], metavar="DIRS", help="prepended to sys.path")
    ap.add_argument("--name", default="")
    ap.add_argument("--vm", choices=VM_CHOICES, default="auto", help="which VM runs the policies (default: auto)")
    args = ap.parse_args(argv)
    try:
        use_rust(args.vm)
    except ValueError as err:
        print(f"--vm: {err}", file=sys.stderr)
        return 2
    # The protocol gets the real stdout; anything else written to fd 1 (an environment's prints) goes to stderr.
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for dirs in reversed(args.path):
        sys.path[:0] = [d for d in dirs.split(os.pathsep) if d]
    factories = []
    for item in args.factories:
        env_id, sep, path = item.partition("=")
        if not sep or not env_id or not path:
            print(f"--env-factory {item!r} is not ID=FILE", file=sys.stderr)
            return 2
        factories.append((env_id, path))
    try:
        return serve(sys.stdin.buffer, out, args.imports, factories, args.name, args.vm)
    except (BrokenPipeError, PipeError) as err:
        # The coordinator went away (or broke the protocol): nothing is left to serve.
        print(f"gprl_py_worker.pipe: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
