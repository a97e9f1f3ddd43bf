"""The checked-in gRPC stubs are what grpcio-tools generates from proto/gprl/v1/gprl.proto today."""

from __future__ import annotations

import gen_stubs
from conftest import PROTO_ROOT


def test_checked_in_stubs_match_the_proto():
    generated = gen_stubs.generate(PROTO_ROOT)
    for name, text in generated.items():
        checked_in = (gen_stubs.STUB_DIR / name).read_text()
        assert checked_in == text, (
            f"{name} is out of date with {PROTO_ROOT / gen_stubs.PROTO_FILE}: run "
            "`.venv/bin/python py-worker/tools/gen_stubs.py`"
        )


def test_stubs_import_and_know_the_service():
    from gprl_py_worker._proto import gprl_pb2, gprl_pb2_grpc

    methods = set(gprl_pb2.DESCRIPTOR.services_by_name["Coordinator"].methods_by_name)
    assert methods >= {"RunInfo", "Register", "Poll"}
    assert hasattr(gprl_pb2_grpc, "CoordinatorStub")
