#!/usr/bin/env python3
"""Regenerates the checked-in gRPC stubs of gprl-py-worker from ``proto/gprl/v1/gprl.proto``.

Run from anywhere after changing the ``.proto``: ``.venv/bin/python py-worker/tools/gen_stubs.py``. It runs
grpcio-tools' bundled protoc (no system protoc needed) and rewrites the one absolute import protoc writes
(``from gprl.v1 import gprl_pb2``) into a relative one, so the stubs live inside the package. The test
``py-worker/tests/test_stubs.py`` calls :func:`generate` and fails when the checked-in files differ.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: The protocol sources.
PROTO_ROOT = HERE.parent.parent / "proto"
#: The proto file, relative to :data:`PROTO_ROOT`.
PROTO_FILE = "gprl/v1/gprl.proto"
#: Where the stubs are checked in.
STUB_DIR = HERE.parent / "gprl_py_worker" / "_proto"
#: The generated files, by name.
STUB_FILES = ("gprl_pb2.py", "gprl_pb2_grpc.py")


def generate(proto_root: Path = PROTO_ROOT) -> dict[str, str]:
    """The stub files for the ``.proto`` under ``proto_root``, as ``{file name: text}``."""
    from grpc_tools import protoc

    with tempfile.TemporaryDirectory() as out:
        args = ["protoc", f"-I{proto_root}", f"--python_out={out}", f"--grpc_python_out={out}", PROTO_FILE]
        if protoc.main(args) != 0:
            raise RuntimeError(f"protoc failed on {proto_root / PROTO_FILE}")
        generated = Path(out) / "gprl" / "v1"
        files = {name: (generated / name).read_text() for name in STUB_FILES}
    files["gprl_pb2_grpc.py"] = files["gprl_pb2_grpc.py"].replace(
        "from gprl.v1 import gprl_pb2 as", "from . import gprl_pb2 as"
    )
    return files


def main() -> int:
    """Writes the stubs into the package."""
    STUB_DIR.mkdir(parents=True, exist_ok=True)
    for name, text in generate().items():
        (STUB_DIR / name).write_text(text)
        print(f"wrote {STUB_DIR / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
