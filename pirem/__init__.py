"""pirem: data-efficient model-based RL for non-prehensile manipulation."""
import os as _os
import sys as _sys

from threadpoolctl import threadpool_limits as _threadpool_limits

# Small matrices only: single-threaded BLAS (see cli/__init__.py).  An explicit setting in the
# environment wins.  The variables act when pirem is imported before numpy; a numpy loaded
# first (a notebook's `import numpy as np`) has started its BLAS threads, and they are limited
# at run time instead (moment matching of a 320-point GP measured 2-12x slower with them on
# this 2-core machine under load).
_BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
if not any(_var in _os.environ for _var in _BLAS_VARS):
    for _var in _BLAS_VARS:
        _os.environ[_var] = "1"
    if "numpy" in _sys.modules:
        _threadpool_limits(limits=1, user_api="blas")
__version__ = "0.1.0"
