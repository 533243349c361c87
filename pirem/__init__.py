"""pirem: data-efficient model-based RL for non-prehensile manipulation."""
import os as _os

# Small matrices only: single-threaded BLAS (see cli/__init__.py); effective when pirem
# is imported before numpy, an explicit environment setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
__version__ = "0.1.0"
