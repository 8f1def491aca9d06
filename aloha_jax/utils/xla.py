"""XLA process flags, set by entry points (scripts, benchmarks, the test suite) before the first
JAX computation; XLA reads `XLA_FLAGS` once, when the backend starts.

jaxlib < 0.11.2 runs a batched LAPACK Cholesky (MJX factors the mass matrix and the Newton
solver's Hessian, vmapped over episodes) by scheduling pieces of the batch on XLA:CPU's intra-op
thread pool and blocking the calling pool thread until they finish. When two such factorisations
run side by side and the pool has no thread left to run the pieces, the program waits forever: on
a 2-core machine a 200-episode transport-and-place sweep does, and two independent `cho_factor`
calls on a [200, 30, 30] batch in one jit reproduce it. The concurrency-optimised scheduler is
what places independent ops side by side; with it off, 2 to 8 independent [1000, 30, 30]
factorisations run to the end. The flag orders independent ops; it does not change what they
compute. jaxlib 0.11.2 runs the batch inline, so the flag is set only for older ones.
"""

from __future__ import annotations

import os
import re
from importlib import metadata

CPU_SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"


def jaxlib_version() -> tuple[int, ...]:
    """(major, minor, patch) of the installed jaxlib; () when it is not installed."""
    try:
        return tuple(int(x) for x in re.findall(r"\d+", metadata.version("jaxlib"))[:3])
    except metadata.PackageNotFoundError:
        return ()


def configure() -> None:
    """Adds the flags this jaxlib needs to `XLA_FLAGS` (never overriding one already given), and
    keeps MuJoCo Warp (the camera renderer) to warnings: at its default level it prints a line
    for every kernel module it loads."""
    version = jaxlib_version()
    flags = os.environ.get("XLA_FLAGS", "")
    if version and version < (0, 11, 2) and CPU_SCHEDULER_FLAG not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {CPU_SCHEDULER_FLAG}=false".strip()
    try:
        import warp
    except ImportError:
        return
    warp.config.log_level = warp.LOG_WARNING
