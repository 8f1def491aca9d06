import sys, numpy as np, jax, jax.numpy as jnp
from aloha_jax import runs
from aloha_jax.data import dataset as dsm
from aloha_jax.policies.act import _Net
wd, ds = sys.argv[1], sys.argv[2]
config, env, policy, params, step = runs.load(wd, "params", None)
data, _ = dsm.load(ds, 1, policy.horizon, config.policy.norm_mode, max_episodes=1)
idx = jnp.asarray([0, 5, 50, 100, 200, 300])
b = data.gather(idx)
images, state = policy._inputs(b["obs"])
act = policy.normalizer.normalize("action", b["action"])
mu, logvar = policy.net.apply(params, state, act, b["action_is_pad"], False, method=_Net.posterior)
print("mu abs mean", float(jnp.abs(mu).mean()), "std", np.exp(0.5*np.asarray(logvar)).mean())
z0 = jnp.zeros_like(mu)
for name, z, train in [("z=0 eval", z0, False), ("z=mu eval", mu, False), ("z=0 train(dropout)", z0, True)]:
    pred, _ = policy.net.apply(params, z, images, state, train, rngs={"dropout": jax.random.PRNGKey(1)})
    err = jnp.abs(pred - act).mean(axis=(1, 2))
    print(name, "normalised L1 per window", np.asarray(err).round(3))
loss, m = policy.loss(params, b, jax.random.PRNGKey(0), train=False)
print("policy.loss eval-mode metrics", {k: float(v) for k, v in m.items()})
ch = policy.sample_chunk(params, jax.tree.map(lambda o: o[0], b["obs"]), jax.random.PRNGKey(0), 1)
print("sample_chunk vs z=0 eval:", float(jnp.abs(policy.normalizer.normalize("action", ch[0]) - policy.net.apply(params, z0[:1], {}, state[:1], False)[0][0]).max()))
preds = []
for r in range(16):
    pred, _ = policy.net.apply(params, z0, images, state, True, rngs={"dropout": jax.random.PRNGKey(100 + r)})
    preds.append(pred)
preds = jnp.stack(preds)
print("train-mode per-rng L1 (mean over rngs)", np.asarray(jnp.abs(preds - act).mean(axis=(2, 3)).mean(0)).round(3))
print("L1 of the rng-averaged train-mode prediction", np.asarray(jnp.abs(preds.mean(0) - act).mean(axis=(1, 2))).round(3))
