"""gprl's Python worker: runs gprl policy bytecode in any gymnasium environment for a gprl coordinator.

Modules: :mod:`bytecode` (decoding and validation), :mod:`vm` (compiling programs to Python functions),
:mod:`action` (outputs to actions), :mod:`spec` (environment specs), :mod:`episode` (one episode),
:mod:`pool` (simulation processes), :mod:`client` (the gRPC session) and :mod:`cli` (the command).
"""

__version__ = "0.1.0"
