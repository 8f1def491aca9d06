import sys, numpy as np, jax, jax.numpy as jnp, flax.linen as nn
from aloha_jax import runs
from aloha_jax.data import dataset as dsm
import flax.linen.attention as A
wd, ds = sys.argv[1], sys.argv[2]
config, env, policy, params, step = runs.load(wd, "params", None)
data, _ = dsm.load(ds, 1, policy.horizon, config.policy.norm_mode, max_episodes=1)
b = data.gather(jnp.asarray([0, 5, 50, 100, 200, 300]))
images, state = policy._inputs(b["obs"])
act = policy.normalizer.normalize("action", b["action"])
z0 = jnp.zeros((6, config.policy.latent_dim))
ON = set()
orig = nn.Dropout.__call__
def patched(self, inputs, deterministic=None, rng=None):
    path = "/".join(self.scope.path)
    site = ("dff" if "decoder" in path else "eff") if "_FF" in path else ("cvae" if "cvae" in path else ("dec" if "decoder" in path else "enc"))
    if site not in ON:
        return inputs
    return orig(self, inputs, deterministic=deterministic, rng=rng)
nn.Dropout.__call__ = patched

for on in [set(), {"eff"}, {"dff"}, {"enc"}, {"dec"}, {"eff", "dff", "enc", "dec"}]:
    ON.clear(); ON.update(on)
    preds = jnp.stack([policy.net.apply(params, z0, images, state, True, rngs={"dropout": jax.random.PRNGKey(100 + r)})[0] for r in range(16)])
    print(sorted(on), "per-rng L1", np.asarray(jnp.abs(preds - act).mean(axis=(0, 2, 3))).round(3), "avg-pred L1", np.asarray(jnp.abs(preds.mean(0) - act).mean(axis=(1, 2))).round(3))
