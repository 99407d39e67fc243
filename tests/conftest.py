import os

os.environ.setdefault("MPLBACKEND", "Agg")
# One BLAS thread, before any test imports numpy, as the `pedibench` command does (pedibench/cli.py): two
# xdist workers with OpenBLAS threads each oversubscribe two cores and slow every small solve.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
