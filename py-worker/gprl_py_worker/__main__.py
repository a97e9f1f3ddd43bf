"""``python -m gprl_py_worker``: the same as the ``gprl-py-worker`` command."""

import sys

from .cli import main

sys.exit(main())
