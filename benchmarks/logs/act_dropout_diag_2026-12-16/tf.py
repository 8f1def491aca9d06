import sys, numpy as np, jax, jax.numpy as jnp
from aloha_jax import runs
wd, ds = sys.argv[1], sys.argv[2]
config, env, policy, params, step = runs.load(wd, "params", None)
d = np.load(ds + "/demos.npz")
A = d["action"][:400]; O = d["obs"][:400]
for t in [0, 5, 50, 100, 200, 300]:
    ch = np.asarray(policy.sample_chunk(params, {k: v for k, v in [("obs", None)]} if False else jnp.asarray(O[t:t+1]), jax.random.PRNGKey(0), 1))[0]
    n = min(len(ch), 400 - t)
    print(t, "chunk[0] err", np.abs(ch[0] - A[t]).max().round(3), "mean err", np.abs(ch[:n] - A[t:t+n]).mean().round(3), "grip", ch[0][[6,13]].round(2), A[t][[6,13]].round(2))
