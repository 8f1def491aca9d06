"""The XLA:CPU setting that `aloha_jax` makes on import (see its docstring): without it, jaxlib
< 0.11.2 hangs forever on two batched Cholesky factorisations running side by side on a machine
with few cores, as MJX's vmapped physics step has them."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

# A fresh process (XLA reads its flags once, when the backend starts): import jax first, then
# envs (which imports aloha_jax), then run two independent [200, 30, 30] factorisations in one
# jit, the case that hung a 2-core machine with the flag unset (2026-12-17).
SCRIPT = textwrap.dedent("""
    import jax, jax.numpy as jnp
    import envs  # noqa: F401
    f = jax.jit(lambda a, b: jax.scipy.linalg.cho_factor(a)[0].sum() + jax.scipy.linalg.cho_factor(b)[0].sum())
    k = jax.random.normal(jax.random.PRNGKey(0), (200, 30, 30))
    a = k @ k.transpose(0, 2, 1) + 30 * jnp.eye(30)
    for i in range(20):
        f(a + i, a + 2 * i).block_until_ready()
    print("done")
""")


def test_batched_factorisations_side_by_side_finish():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["JAX_PLATFORMS"] = "cpu"
    try:
        out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired as e:
        raise AssertionError("two batched Cholesky factorisations in one jit did not finish in 120 s: "
                             "the XLA:CPU pool deadlocked (aloha_jax's flag not applied?)") from e
    assert out.returncode == 0, out.stderr[-2000:]
    assert "done" in out.stdout
