"""FLOP counts for the benchmarks' TFLOP/s columns."""

from __future__ import annotations


def hlo_flops(fn, *args) -> float:
    """FLOPs of one call of `fn(*args)`, counted from the HLO before backend optimisation: a
    compiled program's cost analysis counts a loop body once (not once per iteration), and on the
    GPU nothing inside the cuBLAS / cuDNN custom calls that carry the matmuls and convolutions.
    So pass a loop-free function (one update, one denoiser call) and multiply by the calls."""
    import jax

    cost = jax.jit(fn).lower(*args).cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return float(cost.get("flops", 0.0)) if cost else 0.0
