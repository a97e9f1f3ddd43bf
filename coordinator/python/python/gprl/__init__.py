"""gprl: evolve small, readable control policies for gymnasium environments by multi-objective genetic
programming.

>>> import gprl
>>> run = gprl.train("CartPole-v1", seed=3, generations=10, out="runs/doc-cartpole", quiet=True)  # doctest: +SKIP
>>> run.policy.formula                                                                          # doctest: +SKIP
'action = (theta + theta_dot) > 0'

:func:`train` runs the same evolution as the ``gprl train`` command (the same files, byte for byte), native
environments in-process and any other gymnasium environment, or an environment class or factory of your own, in
Python worker processes it starts. :func:`load` reads a run directory back, :func:`evaluate` re-tests a policy.
Reference: docs/python.md.
"""

from ._core import GprlError, version as _version
from ._policy import Policy, Run, load
from ._train import evaluate, train
from ._ray import RayWorkers, ray_workers
from ._workers import start_workers

__version__ = _version()

__all__ = [
    "GprlError", "Policy", "RayWorkers", "Run", "evaluate", "load", "ray_workers", "start_workers", "train", "__version__"
]
