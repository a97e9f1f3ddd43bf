"""Shared pytest fixtures and paths for the gprl-py-worker tests."""

from __future__ import annotations

import sys
from pathlib import Path

#: The repository root (``py-worker/..``).
REPO = Path(__file__).resolve().parents[2]
#: The protocol sources the stubs are generated from.
PROTO_ROOT = REPO / "proto"
#: The shared bytecode vectors.
VECTORS = PROTO_ROOT / "testdata" / "vm_vectors.json"
#: The shared action-mapping and behaviour-descriptor vectors.
ACTION_VECTORS = PROTO_ROOT / "testdata" / "action_vectors.json"

# Test the source tree, not whatever copy of the package is installed; the tools directory holds the stub
# generator the stub test runs.
sys.path.insert(0, str(REPO / "py-worker"))
sys.path.insert(0, str(REPO / "py-worker" / "tools"))
