"""``python -m gprl_py_worker.health`` (the Python image's health check) against a gRPC health service whose
answers are scripted, and its hand-written encoding of the two health messages. The Rust test
``tests/tests/it/deploy.rs`` also runs it against a real coordinator."""

from __future__ import annotations

import socket
from concurrent import futures

import grpc
import pytest

from gprl_py_worker import health


def serve(statuses: dict[str, int]) -> tuple[grpc.Server, int, list[bytes]]:
    """A health service answering ``statuses`` (NOT_FOUND for any other service), raw bytes in and out."""
    seen: list[bytes] = []

    def check(request: bytes, context) -> bytes:
        seen.append(request)
        service = request[2:].decode() if request else ""
        if service not in statuses:
            context.abort(grpc.StatusCode.NOT_FOUND, "unknown service")
        # Field 1 (varint), then a field from the future (7, length-delimited) that a reader must skip.
        return b"\x08" + bytes([statuses[service]]) + b"\x3a\x02hi"

    handler = grpc.method_handlers_generic_handler(
        "grpc.health.v1.Health", {"Check": grpc.unary_unary_rpc_method_handler(check)}
    )
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=2))
    server.add_generic_rpc_handlers((handler,))
    port = server.add_insecure_port("127.0.0.1:0")
    server.start()
    return server, port, seen


def test_the_messages_encode_as_protobuf_does():
    # protoc's encoding of HealthCheckRequest{service: "gprl.v1.Coordinator"}.
    assert health.encode_request("gprl.v1.Coordinator") == b"\x0a\x13gprl.v1.Coordinator"
    assert health.encode_request("") == b""
    assert health.decode_status(b"\x08\x01") == 1
    assert health.decode_status(b"") == 0
    assert health.decode_status(b"\x12\x01x\x08\x02") == 2
    with pytest.raises(ValueError):
        health.decode_status(b"\x08")


def test_exit_status_follows_the_serving_status(capsys):
    server, port, seen = serve({health.DEFAULT_SERVICE: 1, "paused": 2})
    url = f"http://127.0.0.1:{port}"
    try:
        assert health.main([url]) == 0
        assert "is serving gprl.v1.Coordinator" in capsys.readouterr().out
        assert seen[-1] == health.encode_request(health.DEFAULT_SERVICE)
        assert health.main([url, "--service", "paused"]) == 1
        assert "NOT_SERVING" in capsys.readouterr().err
        assert health.main([url, "--service", "other"]) == 1
        assert "NOT_FOUND" in capsys.readouterr().err
    finally:
        server.stop(None)


def test_nobody_listening_fails():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert health.main([f"http://127.0.0.1:{port}", "--timeout", "1"]) == 1


def test_the_worker_is_found_in_proc(tmp_path):
    def write(pid: str, *words: str) -> None:
        (tmp_path / pid).mkdir(exist_ok=True)
        (tmp_path / pid / "cmdline").write_bytes(b"\0".join(w.encode() for w in words) + b"\0")

    (tmp_path / "self").mkdir()
    write("1", "/sbin/tini", "--", "sleep")
    write("9", "python", "/opt/gprl/bin/gprl-py-worker", "--coordinator=http://c:1", "--tls-domain", "d")
    assert health.worker_target(tmp_path) == health.Target("http://c:1", None, "d")
    write("1", "python", "gprl-py-worker", "--coordinator", "https://one:2", "--tls-ca", "/ca.pem")
    target = health.worker_target(tmp_path)
    assert (target.url, str(target.tls_ca)) == ("https://one:2", "/ca.pem")


def test_bad_arguments_exit_two():
    for argv in ([], ["--of-worker", "http://x:1"], ["--of-worker", "--tls-ca", "ca.pem"]):
        with pytest.raises(SystemExit) as exit_:
            health.main(argv)
        assert exit_.value.code == 2
