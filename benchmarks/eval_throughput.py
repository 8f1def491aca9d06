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
`--precisions=fp32,bf16` times each row with the U-Net's matmuls and convolutions in float32 and in
bfloat16 (`policy.dtype`; float32 weights either way). Rows are also merged, by card, policy,
decoder, samples, denoising, E and precision, into `--out` (benchmarks/results/eval_throughput.json),
with minutes per 1000 x 300 cell and the fraction of `--peak_tflops`.
"""

from __future__ import annotations

import os
import time

from absl import app, flags

from benchmarks.rows import card, merge_rows
from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_list("episodes", ["256", "1024", "4096"], "episode batch sizes E")
flags.DEFINE_list("decoders", ["closed_loop", "bid"], "decoders")
flags.DEFINE_list("samplers", ["ddim10", "ddpm100"], "diffusion samplers: ddimK or ddpmK")
flags.DEFINE_integer("steps", 20, "control steps timed per rollout")
flags.DEFINE_integer("host_steps", 10, "steps timed for the host loop")
flags.DEFINE_string("down_dims", "256,512,1024", "U-Net widths (Diffusion Policy's default)")
flags.DEFINE_float("peak_tflops", 790.0, "the card's dense bf16 matmul peak, TFLOP/s")
flags.DEFINE_list("rows", [], "decoder:sampler:E rows to time, in this order (instead of decoders x samplers x "
                  "episodes), e.g. closed_loop:ddpm100:1024,bid:ddim10:1024")
flags.DEFINE_list("precisions", ["fp32"], "U-Net compute precision per row: fp32, bf16")
flags.DEFINE_string("out", os.path.join("benchmarks", "results", "eval_throughput.json"), "rows file (merged)")
flags.DEFINE_integer("compile_threads", 8, "programs compiled side by side before the first row is timed")


PRECISIONS = {"fp32": "float32", "bf16": "bfloat16"}
KEY = ("card", "policy", "decoder", "samples", "denoise", "E", "precision")


def policy_name() -> str:
    """unet_released at Diffusion Policy's widths, unet_small at the shipped policy's, else unet_<widths>."""
    from aloha_jax.policies.diffusion import unet_size

    return "unet_" + unet_size(FLAGS.down_dims.split(","))


def make_policy(sampler: str, precision: str = "fp32"):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from aloha_jax import policies
    from aloha_jax.data import normalize

    cfg = policies.default_config("diffusion")
    kind, k = sampler[:4], int(sampler[4:])
    cfg.sampler, cfg.num_inference_steps = kind, k
    cfg.down_dims = tuple(int(x) for x in FLAGS.down_dims.split(","))
    cfg.dtype = PRECISIONS[precision]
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

    from aloha_jax.policies.diffusion.model import _Net
    from benchmarks.flops import hlo_flops

    cond_dim = policy.obs_horizon * 5
    x = jnp.zeros((batch, policy.horizon, policy.action_size))
    t = jnp.zeros((batch,), jnp.int32)
    c = jnp.zeros((batch, cond_dim))
    per_call = hlo_flops(lambda p, x, t, c: policy.net.apply(p, x, t, c, method=_Net.denoise), params, x, t, c)
    return per_call * len(policy.timesteps()) * planning_calls


def row_programs(env, policy, params, name: str, e: int) -> dict:
    """One row's programs, traced and lowered, not yet compiled: {"lowered": {program: Lowered},
    "args": {program: its arguments}, ...} for the fused rollout, the policy's sampling alone,
    the physics alone and the host loop's two device calls (plan + act, env step)."""
    import jax
    import jax.numpy as jnp

    from aloha_jax import decoding
    from aloha_jax.eval import rollout
    from aloha_jax.eval import episode_keys

    dec = decoding.make(name, policy)
    keys = episode_keys(0, e)
    bid = isinstance(dec, decoding.BID)
    weak = policy if bid else None
    n = 2 * dec.num_samples if bid else 1  # samples per episode and planning call
    obs = jnp.zeros((e, policy.obs_horizon, 5)) + 256.0
    state = jax.jit(jax.vmap(env.reset))(keys)
    act = jnp.full((e, 2), 256.0)
    ds = jax.vmap(lambda _: dec.init(2, policy.chunk_size))(jnp.arange(e))
    sf = lambda h: (lambda k, m, **kw: policy.sample_chunk(params, h, k, m, **kw))
    wf = (lambda h: sf(h)) if weak else (lambda h: None)

    def physics(s):
        return jax.lax.scan(lambda s, _: (jax.vmap(env.step)(s, act), None), s, None, length=FLAGS.steps)[0].reward

    fns = {
        "fused": (rollout.make_rollout(env, policy, dec, FLAGS.steps, weak_policy=weak),
                  (params, keys, jnp.float32(0.0), params if weak else None)),
        # the halves alone: one planning call's sampling on the same batch (x steps), and physics
        "sample": (jax.vmap(lambda h, k: policy.sample_chunk(params, h, k, n)), (obs, keys)),
        "physics": (physics, (state,)),
        # the host loop's device calls: the policy + decoder, then the env step (replan_every is 1
        # for these closed-loop decoders)
        "plan_act": (jax.vmap(lambda d, h, k: dec.act(dec.plan(d, sf(h), k, wf(h)))), (ds, obs, keys)),
        "step": (jax.vmap(env.step), (state, act)),
    }
    return {"lowered": {k: jax.jit(f).lower(*a) for k, (f, a) in fns.items()},
            "args": {k: a for k, (f, a) in fns.items()},
            "samples": n, "flops": policy_flops(policy, params, e * n, -(-FLAGS.steps // dec.replan_every)),
            "keys": keys, "obs": obs, "state": state, "ds": ds}


def time_row(p: dict, e: int) -> dict:
    """Times one row's compiled programs (p["compiled"]) -> its columns."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    c, a = p["compiled"], p["args"]
    fused = timed(c["fused"], *a["fused"])
    t_pol = timed(c["sample"], *a["sample"]) * FLAGS.steps
    t_phys = timed(c["physics"], *a["physics"])
    fold = jax.jit(jax.vmap(jax.random.fold_in, in_axes=(0, None)))
    push = jax.jit(lambda h, o: jnp.concatenate([h[:, 1:], o[:, None]], axis=1))
    carry = [p["state"], p["obs"], p["ds"]]

    def host_step(t):  # actions to the host and back, one dispatch per call, as the reference
        s, h, ds = carry
        act, ds = c["plan_act"](ds, h, fold(p["keys"], t))
        s = c["step"](s, jnp.asarray(np.asarray(act)))
        h = push(h, jnp.asarray(np.asarray(s.obs)))
        carry[:] = [s, h, ds]

    host_step(0)  # the small helpers' compile
    t0 = time.perf_counter()
    for t in range(1, FLAGS.host_steps + 1):
        host_step(t)
    t_host = (time.perf_counter() - t0) * FLAGS.steps / FLAGS.host_steps
    return dict(fused=e * FLAGS.steps / fused, host=e * FLAGS.steps / t_host, pol=t_pol / fused,
                phys=t_phys / fused, tflops=p["flops"] / fused / 1e12)


def write_rows(rows: list[dict]) -> None:
    """The timed rows as `--out`'s rows (merged by KEY with the file's other rows)."""
    from aloha_jax.utils import io

    name, commit = card(), io.git_commit()
    out = [{"card": name, "commit": commit, "policy": policy_name(), "decoder": r["decoder"], "samples": r["samples"],
            "denoise": r["sampler"], "E": r["e"], "precision": r["precision"], "episode_steps_per_s": r["fused"],
            "min_per_cell": 1000 * 300 / r["fused"] / 60,
            "frac_peak": r["tflops"] / FLAGS.peak_tflops if r["tflops"] == r["tflops"] else None,
            "host_loop_steps_per_s": r["host"]} for r in rows]
    merge_rows(FLAGS.out, out, KEY)


def main(argv):
    del argv
    from concurrent.futures import ThreadPoolExecutor

    import jax

    import envs

    d = jax.devices()[0]
    print(f"# eval throughput, Push-T + Diffusion Policy (down_dims {FLAGS.down_dims}) on {d.platform}: "
          f"{getattr(d, 'device_kind', '')}, jax {jax.__version__}, {FLAGS.steps} steps per rollout", flush=True)
    env = envs.load("pusht")
    bad = sorted(set(FLAGS.precisions) - set(PRECISIONS))
    if bad:
        raise app.UsageError(f"--precisions: unknown {bad}; valid: {list(PRECISIONS)}")
    wanted = [(n, s, int(e)) for n in FLAGS.decoders for s in FLAGS.samplers for e in FLAGS.episodes]
    if FLAGS.rows:
        try:
            wanted = [(n, s, int(e)) for n, s, e in (r.split(":") for r in FLAGS.rows)]
        except ValueError:
            raise app.UsageError(f"--rows must be decoder:sampler:E items, got {FLAGS.rows}")
    policies, specs = {}, []
    for prec in FLAGS.precisions:
        for name, sampler, e in wanted:
            if (sampler, prec) not in policies:
                policies[sampler, prec] = make_policy(sampler, prec)
            specs.append((name, sampler, e, prec, row_programs(env, *policies[sampler, prec], name, e)))
    # XLA compiles with the GIL released, so the rows' programs (five each) compile side by side
    # on the host's cores; tracing and lowering above are Python and ran one at a time.
    t0 = time.perf_counter()
    jobs = [(p, k) for *_, p in specs for k in p["lowered"]]
    with ThreadPoolExecutor(max(1, FLAGS.compile_threads)) as pool:
        done = list(pool.map(lambda job: job[0]["lowered"][job[1]].compile(), jobs))
    for (p, k), compiled in zip(jobs, done):
        p.setdefault("compiled", {})[k] = compiled
    print(f"# {len(jobs)} programs of {len(specs)} rows compiled in {time.perf_counter() - t0:.0f} s "
          f"({FLAGS.compile_threads} threads)", flush=True)
    rows = []
    for name, sampler, e, prec, p in specs:
        try:
            rows.append(dict(decoder=name, sampler=sampler, e=e, precision=prec, samples=p["samples"], **time_row(p, e)))
        except Exception as err:  # e.g. out of device memory at the largest E: the other rows still run
            print(f"  ... {name} {sampler} {prec} E={e}: failed: {str(err).splitlines()[0][:200]}", flush=True)
            continue
        finally:
            del p["compiled"]  # the row's executables and buffers go before the next row runs
        r = rows[-1]
        # every column as soon as the row is timed
        print(f"  ... {name} {sampler} {prec} E={e}: fused {r['fused']:,.0f} steps/s, host loop {r['host']:,.0f} "
              f"({r['fused'] / r['host']:.2f}x), policy share {r['pol']:.2f}, physics share {r['phys']:.2f}, "
              f"{r['tflops']:.1f} TFLOP/s", flush=True)  # nan: no FLOP count (benchmarks.flops)
    print()
    write_rows(rows)
    print("| decoder | sampler | precision | E | fused episode-steps/s | episodes/s (300 steps) | host loop steps/s | fused / host | policy share | physics share | TFLOP/s | % peak |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['decoder']} | {r['sampler']} | {r['precision']} | {r['e']} | {r['fused']:,.0f} | {r['fused'] / 300:,.1f} | "
              f"{r['host']:,.0f} | {r['fused'] / r['host']:.1f} | {r['pol']:.2f} | {r['phys']:.2f} | "
              f"{r['tflops']:.1f} | {100 * r['tflops'] / FLAGS.peak_tflops:.1f} |")


if __name__ == "__main__":
    cli.run(main)
