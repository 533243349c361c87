"""Test configuration: single-threaded BLAS before numpy is imported.

Every matrix in pirem is small; multi-threaded OpenBLAS only adds contention on a
2-core machine (GP fits measured 5-60x slower).  An explicit setting wins.
"""
import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
