"""aloha_jax: MJX environments, JAX/Flax chunking policies and decoders, fused evaluation.

Importing the package sets one XLA:CPU flag where the installed jaxlib needs it (below). XLA reads
its flags when JAX's backend starts, so import aloha_jax before the first JAX computation.
"""

import os as _os
import re as _re
from importlib import metadata as _metadata

# jaxlib < 0.11.2 runs a batched LAPACK Cholesky (MJX factors the mass matrix and the Newton
# solver's Hessian, vmapped over episodes) by scheduling pieces of the batch on XLA:CPU's
# intra-op thread pool and blocking the calling pool thread until they finish. When two such
# factorisations run side by side and the pool has no thread left to run the pieces, the program
# waits forever: a 2-core machine hung this way in a 200-episode transport-and-place sweep
# (2026-12-17), and two independent cho_factor calls on a [200, 30, 30] batch in one jit reproduce
# it. XLA's concurrency-optimised scheduler is what places independent ops side by side; with it
# off, 2 to 8 independent [1000, 30, 30] factorisations ran to the end on the same machine. jaxlib
# 0.11.2 runs the batch inline, and the GPU box has it, so the flag is set only for older ones.
_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"


def _jaxlib_version() -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in _re.findall(r"\d+", _metadata.version("jaxlib"))[:3])
    except _metadata.PackageNotFoundError:
        return ()


_JAXLIB = _jaxlib_version()  # () when jaxlib is not installed: nothing to set
if _JAXLIB and _JAXLIB < (0, 11, 2) and _FLAG not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = f"{_os.environ.get('XLA_FLAGS', '')} {_FLAG}=false".strip()
