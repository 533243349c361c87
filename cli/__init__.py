"""Command-line interface of pirem."""
import os as _os

# Every linear-algebra call in pirem is on small matrices (tens to hundreds of rows):
# a multi-threaded BLAS only adds thread start-up and contention (measured: an 80x80
# potri 30 ms with OpenBLAS threads on a loaded 2-core machine, 0.3 ms with one).
# Must run before numpy is imported; an explicit setting in the environment wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
