import os

# deterministic, quiet, two-core-friendly test runs
os.environ.setdefault("OMP_NUM_THREADS", "2")
