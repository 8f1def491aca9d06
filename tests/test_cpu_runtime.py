"""The XLA process flags entry points set (`aloha_jax.utils.xla`): without the CPU scheduler flag,
jaxlib < 0.11.2 hangs forever on two batched Cholesky factorisations running side by side on a
machine with few cores, as MJX's vmapped physics step has them."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

from aloha_jax.utils import xla

# A fresh process (XLA reads its flags once, when the backend starts): the entry-point setup,
# then two independent [200, 30, 30] factorisations in one jit, the case that hangs a 2-core
# machine with the flag unset.
SCRIPT = textwrap.dedent("""
    from aloha_jax.utils import xla
    xla.configure()
    import jax, jax.numpy as jnp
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
                             "the XLA:CPU pool deadlocked (the scheduler flag not applied?)") from e
    assert out.returncode == 0, out.stderr[-2000:]
    assert "done" in out.stdout


def test_configure_sets_the_flag_only_for_old_jaxlibs_and_keeps_given_flags(monkeypatch):
    flag = f"{xla.CPU_SCHEDULER_FLAG}=false"
    for version, want in [((0, 10, 2), True), ((0, 11, 1), True), ((0, 11, 2), False), ((), False)]:
        monkeypatch.setattr(xla, "jaxlib_version", lambda v=version: v)
        monkeypatch.setenv("XLA_FLAGS", "--xla_other=1")
        xla.configure()
        assert (flag in os.environ["XLA_FLAGS"]) == want, version
        assert os.environ["XLA_FLAGS"].startswith("--xla_other=1")
    monkeypatch.setattr(xla, "jaxlib_version", lambda: (0, 10, 2))
    monkeypatch.setenv("XLA_FLAGS", f"{xla.CPU_SCHEDULER_FLAG}=true")
    xla.configure()
    assert os.environ["XLA_FLAGS"] == f"{xla.CPU_SCHEDULER_FLAG}=true"  # the user's own setting stays
