"""pirem: data-efficient model-based RL for non-prehensile manipulation."""
import os as _os
import sys as _sys

from threadpoolctl import threadpool_limits as _threadpool_limits

#: The environment variables that set the BLAS thread count.
BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

# Every linear-algebra call in pirem is on small matrices (tens to hundreds of rows): a
# multi-threaded BLAS only adds thread start-up and contention (an 80x80 potri 30 ms with OpenBLAS
# threads on a loaded 2-core machine, 0.3 ms with one).  An explicit setting in the environment
# wins.  The variables act when pirem is imported before numpy; a numpy loaded first (a notebook's
# `import numpy as np`) has started its BLAS threads, and they are limited at run time instead
# (moment matching of a 320-point GP measured 2-12x slower with them on that machine under load).
_explicit = any(_var in _os.environ for _var in BLAS_THREAD_VARS)
for _var in BLAS_THREAD_VARS:
    _os.environ.setdefault(_var, "1")
if not _explicit and "numpy" in _sys.modules:
    _threadpool_limits(limits=1, user_api="blas")
__version__ = "0.1.0"
