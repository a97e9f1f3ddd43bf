"""A module whose import never returns (``--import gprl_test_hang``): a worker stuck before it registers."""

import time

time.sleep(3600)
