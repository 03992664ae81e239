"""The command line's thread policy: one BLAS/OpenMP thread, set before numpy loads.

One thread is as fast as two for lfdpipe's array sizes and much faster on a busy machine
(FIELD-NOTES: ``lfd fit`` took 98-110 s with the libraries' default threads, 11 s with
one). Setting the variables before numpy is imported makes that hold from any shell, not
only through ``make``, and in the worker processes; a value the user set is kept.

Arrow allocates from the C library's allocator, not its bundled mimalloc: mimalloc keeps
freed pages of the Parquet writer's thread, and a bulk ingest of the 50.7 MB benchmark
log peaked at 302-317 MB with it against 231-260 MB with the system allocator, in the
same time (``make bench``, bench_ingest).
"""

from __future__ import annotations

import os

__all__ = ["THREAD_VARIABLES"]

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

for _name in THREAD_VARIABLES:
    os.environ.setdefault(_name, "1")
os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")
