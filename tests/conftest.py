"""Test configuration: single-threaded BLAS before numpy is imported.

Every matrix in pirem is small; multi-threaded OpenBLAS only adds contention on a
2-core machine (GP fits measured 5-60x slower).  An explicit setting wins.
"""
import pirem  # noqa: F401  (first: one BLAS thread, pirem/__init__.py)
