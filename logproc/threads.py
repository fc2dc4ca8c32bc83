"""How many threads the numeric libraries use: the CPUs this process may run on (its
affinity, not the machine's count), or what the user asks for.

A process never assumes it has the machine: with more threads than free cores, OpenMP's
spinning workers steal each other's time slices and throughput collapses instead of
sharing. So the default follows ``os.sched_getaffinity``, and waiting workers sleep
(``OMP_WAIT_POLICY=PASSIVE``) instead of spinning.
"""

from __future__ import annotations

import os

#: read by OpenMP, MKL and OpenBLAS when they load: set before torch / numpy are imported
_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def available_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


def configure_threads(requested: int | None = None) -> int:
    """Set the thread counts for this process and return it: ``requested``, else an
    ``OMP_NUM_THREADS`` the user set, else the CPUs it may use. Before torch is imported this
    only sets environment variables; after, it also tells torch and OpenCV."""
    import sys

    env = os.environ.get("OMP_NUM_THREADS", "")
    n = requested if requested is not None else (int(env) if env.isdigit() and int(env) > 0 else available_cpus())
    n = max(1, n)
    for name in _ENV:
        if requested is not None or not os.environ.get(name):
            os.environ[name] = str(n)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)
    if "cv2" in sys.modules:
        sys.modules["cv2"].setNumThreads(n)
    return n
