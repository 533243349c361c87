"""pirem runs its small-matrix linear algebra on one BLAS thread, whatever the import order.

Oracle: threadpoolctl's report of the BLAS thread count in a fresh interpreter.  Each child
starts with two BLAS threads (set at run time after numpy is loaded, as a multi-core machine's
default gives), so the check can fail on any machine."""
import json
import os
import subprocess
import sys

import pytest

from pirem import BLAS_THREAD_VARS

pytestmark = pytest.mark.fast

CHILD = """
import json, numpy, threadpoolctl
threadpoolctl.threadpool_limits(limits=2, user_api="blas")
before = max(i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas")
import pirem
after = max(i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas")
print(json.dumps([before, after]))
"""


def _threads(env_extra: dict) -> list[int]:
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARS}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_numpy_imported_first_is_limited_to_one_thread():
    assert _threads({}) == [2, 1]


def test_an_explicit_environment_setting_wins():
    assert _threads({"OPENBLAS_NUM_THREADS": "2"}) == [2, 2]
