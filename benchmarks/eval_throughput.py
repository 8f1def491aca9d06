"""Evaluation throughput: episodes/s of the fused rollout (decoder + env in one jit) for Push-T +
Diffusion Policy, against a host loop in the same run, with the time split into policy and
physics and the achieved TFLOP/s.

    python -m benchmarks.eval_throughput --episodes=256,1024,4096 --samplers=ddim10,ddpm100

Rows: decoder (closed_loop: one chunk per step; bid: 15 strong + 15 weak candidates per step) x
sampler x E episodes, `--steps` control steps each. "host loop" runs the same evaluation the way
the reference code does: a Python loop calling the jitted policy once per step, moving actions to
the host and stepping the environment with one dispatch per step. "policy" and "physics" time
the two halves alone (the same sampler calls on the same batch; env steps with fixed actions).
The policy's weights are a fresh initialisation (speed does not depend on training).
"""

from __future__ import annotations

import time

from absl import app, flags

FLAGS = flags.FLAGS
flags.DEFINE_list("episodes", ["256", "1024", "4096"], "episode batch sizes E")
flags.DEFINE_list("decoders", ["closed_loop", "bid"], "decoders")
flags.DEFINE_list("samplers", ["ddim10", "ddpm100"], "diffusion samplers: ddimK or ddpmK")
flags.DEFINE_integer("steps", 20, "control steps timed per rollout")
flags.DEFINE_integer("host_steps", 10, "steps timed for the host loop")
flags.DEFINE_string("down_dims", "256,512,1024", "U-Net widths (Diffusion Policy's default)")
flags.DEFINE_float("peak_tflops", 790.0, "the card's dense bf16 matmul peak, TFLOP/s")


def make_policy(sampler: str):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from aloha_jax import policies
    from aloha_jax.data import normalize

    cfg = policies.default_config("diffusion")
    kind, k = sampler[:4], int(sampler[4:])
    cfg.sampler, cfg.num_inference_steps = kind, k
    cfg.down_dims = tuple(int(x) for x in FLAGS.down_dims.split(","))
    rng = np.random.default_rng(0)
    obs = np.concatenate([rng.uniform(0, 512, (64, 4)), rng.uniform(-3, 3, (64, 1))], 1).astype(np.float32)
    act = rng.uniform(0, 512, (64, 2)).astype(np.float32)
    policy = policies.make(cfg, normalize.fit(obs, act), 2)
    batch = {"obs": jnp.asarray(obs[:2, None].repeat(2, 1)), "action": jnp.zeros((2, 16, 2)),
             "action_is_pad": jnp.zeros((2, 16), bool)}
    return policy, jax.jit(policy.init)(jax.random.PRNGKey(0), batch)  # one compile, not one per op


def timed(fn, *args):
    import jax

    jax.block_until_ready(fn(*args))
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0


def policy_flops(policy, params, batch: int, planning_calls: int) -> float:
    """FLOPs the policy spends in one rollout: the U-Net at `batch` samples (episodes x
    candidates) times the sampler's steps, times the planning calls (`flops.hlo_flops` of one
    denoiser call; the observation encoder of state policies is a reshape and adds nothing)."""
    import jax.numpy as jnp

    from aloha_jax.policies.diffusion import _Net
    from benchmarks.flops import hlo_flops

    cond_dim = policy.obs_horizon * 5
    x = jnp.zeros((batch, policy.horizon, policy.action_size))
    t = jnp.zeros((batch,), jnp.int32)
    c = jnp.zeros((batch, cond_dim))
    per_call = hlo_flops(lambda p, x, t, c: policy.net.apply(p, x, t, c, method=_Net.denoise), params, x, t, c)
    return per_call * len(policy.timesteps()) * planning_calls


def main(argv):
    del argv
    import jax
    import jax.numpy as jnp
    import numpy as np

    import envs
    from aloha_jax import decoding, rollout
    from aloha_jax.evaluate import episode_keys

    d = jax.devices()[0]
    print(f"# eval throughput, Push-T + Diffusion Policy (down_dims {FLAGS.down_dims}) on {d.platform}: "
          f"{getattr(d, 'device_kind', '')}, jax {jax.__version__}, {FLAGS.steps} steps per rollout")
    env = envs.load("pusht")
    rows = []
    for sampler in FLAGS.samplers:
        policy, params = make_policy(sampler)
        for name in FLAGS.decoders:
            dec = decoding.make(name, policy)
            for e in map(int, FLAGS.episodes):
                keys = episode_keys(0, e)
                weak = policy if name == "bid" else None
                run = jax.jit(rollout.make_rollout(env, policy, dec, FLAGS.steps, weak_policy=weak))
                args = (params, keys, jnp.float32(0.0), params if weak else None)
                fused = timed(run, *args)
                # The halves alone: every planning call's sampling on the same batch, and physics.
                n = 1 if name != "bid" else 2 * dec.num_samples
                fl = policy_flops(policy, params, e * n, -(-FLAGS.steps // dec.replan_every))
                obs = jnp.zeros((e, policy.obs_horizon, 5)) + 256.0
                sample = jax.jit(jax.vmap(lambda h, k: policy.sample_chunk(params, h, k, n)))
                t_pol = timed(sample, obs, keys) * FLAGS.steps
                state = jax.jit(jax.vmap(env.reset))(keys)
                act = jnp.full((e, 2), 256.0)

                def physics(s):
                    return jax.lax.scan(lambda s, _: (jax.vmap(env.step)(s, act), None), s, None, length=FLAGS.steps)[0].reward
                t_phys = timed(jax.jit(physics), state)
                # Host loop: the jitted policy + decoder once per step, actions to the host, then
                # one env dispatch per step (replan_every is 1 for these closed-loop decoders).
                step = jax.jit(jax.vmap(env.step))
                sf = lambda h: (lambda k, m, **kw: policy.sample_chunk(params, h, k, m, **kw))
                wf = (lambda h: sf(h)) if weak else (lambda h: None)
                plan_act = jax.jit(jax.vmap(lambda ds, h, k: dec.act(dec.plan(ds, sf(h), k, wf(h)))))
                fold = jax.jit(jax.vmap(jax.random.fold_in, in_axes=(0, None)))
                push = jax.jit(lambda h, o: jnp.concatenate([h[:, 1:], o[:, None]], axis=1))
                carry = [state, obs, jax.vmap(lambda _: dec.init(2, policy.chunk_size))(jnp.arange(e))]

                def host_step(t):
                    s, h, ds = carry
                    a, ds = plan_act(ds, h, fold(keys, t))
                    s = step(s, jnp.asarray(np.asarray(a)))
                    h = push(h, jnp.asarray(np.asarray(s.obs)))
                    carry[:] = [s, h, ds]

                host_step(0)  # compile
                t0 = time.perf_counter()
                for t in range(1, FLAGS.host_steps + 1):
                    host_step(t)
                t_host = (time.perf_counter() - t0) * FLAGS.steps / FLAGS.host_steps
                rows.append(dict(decoder=name, sampler=sampler, e=e, fused=e * FLAGS.steps / fused,
                                 host=e * FLAGS.steps / t_host, pol=t_pol / fused, phys=t_phys / fused,
                                 tflops=fl / fused / 1e12))
                r = rows[-1]
                # every column now, so that a run cut before the table keeps this row whole
                print(f"  ... {name} {sampler} E={e}: fused {r['fused']:,.0f} steps/s, host loop {r['host']:,.0f} "
                      f"({r['fused'] / r['host']:.2f}x), policy share {r['pol']:.2f}, physics share {r['phys']:.2f}, "
                      f"{r['tflops']:.1f} TFLOP/s", flush=True)  # nan: no FLOP count (benchmarks.flops)
    print()
    print("| decoder | sampler | E | fused episode-steps/s | episodes/s (300 steps) | host loop steps/s | fused / host | policy share | physics share | TFLOP/s | % peak |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['decoder']} | {r['sampler']} | {r['e']} | {r['fused']:,.0f} | {r['fused'] / 300:,.1f} | "
              f"{r['host']:,.0f} | {r['fused'] / r['host']:.1f} | {r['pol']:.2f} | {r['phys']:.2f} | "
              f"{r['tflops']:.1f} | {100 * r['tflops'] / FLAGS.peak_tflops:.1f} |")


if __name__ == "__main__":
    app.run(main)
