"""Generated gRPC stubs of ``proto/gprl/v1/gprl.proto`` (``py-worker/tools/gen_stubs.py`` writes them)."""
