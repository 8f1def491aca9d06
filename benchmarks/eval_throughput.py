"""Evaluation throughput: episodes/s of the fused rollout (decoder + env in one jit) for Push-T +
Diffusion Policy, against a host loop in the same run, with the time split into policy, physics
and BID's selection, the achieved TFLOP/s and GB/s, and how the cost grows with the work.

    python -m benchmarks.eval_throughput --batches=256,1024,4096 --samplers=ddim10,ddpm100 --precisions=fp32,bf16

Rows: decoder (closed_loop: one chunk per step; bid: N strong + N weak candidates per step,
`--num_samples`) x sampler x E episodes x precision x U-Net convolution (`--conv_impls`) x, for
BID, one sampler call per policy or both in one over the stacked parameters (`--weak_calls`).
Each rollout runs `--steps` control steps at DDIM 10 (fewer where the sampler has more steps, the
same policy work per row). "host loop" runs the same evaluation the way the reference code does:
a Python loop calling the jitted policy once per step, moving actions to the host and stepping
the environment with one dispatch per step. "policy", "physics" and "select" time the parts alone
(the sampler calls on the same batch; env steps with fixed actions; BID's selection on random
candidates), as shares of the fused time. The policy's weights are a fresh initialisation
(speed does not depend on training). Precision: the U-Net's matmuls and convolutions in float32
or bfloat16 (`policy.dtype`; float32 weights either way). FLOPs and bytes are XLA's counts for
one denoiser call (`benchmarks.flops`) times the calls. After the rows, a scaling table: time per
step against E, N and denoising steps, and the regime each group is in, with its evidence.
`--trace_dir` writes a `jax.profiler` trace of the first row's fused rollout (TensorBoard /
Perfetto) and prints its device time by kernel kind (`benchmarks.trace_summary`). Rows are merged, by card, policy, decoder, samples, denoising, E, precision,
convolution and weak call, into `--out` (benchmarks/results/eval_throughput.json), with minutes per
1000 x 300 cell and the fraction of `--peak_tflops`.
"""

from __future__ import annotations

import os
import time

from absl import app, flags

from benchmarks.rows import device_counts, merge_rows, traced
from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_list("batches", ["256", "1024", "4096"], "episode batch sizes E")
flags.DEFINE_list("decoders", ["closed_loop", "bid"], "decoders")
flags.DEFINE_list("samplers", ["ddim10", "ddpm100"], "diffusion samplers: ddimK or ddpmK")
flags.DEFINE_integer("steps", 20, "control steps timed per rollout")
flags.DEFINE_integer("host_steps", 10, "steps timed for the host loop")
flags.DEFINE_string("down_dims", "256,512,1024", "U-Net widths (Diffusion Policy's default)")
flags.DEFINE_float("peak_tflops", 790.0, "the card's dense bf16 matmul peak, TFLOP/s")
flags.DEFINE_list("rows", [], "decoder:sampler:E rows to time, in this order (instead of decoders x samplers x "
                  "episodes), e.g. closed_loop:ddpm100:1024,bid:ddim10:1024")
flags.DEFINE_list("precisions", ["fp32", "bf16"], "U-Net compute precision per row: fp32, bf16")
flags.DEFINE_list("conv_impls", ["auto"], "U-Net convolution programs per row (nets.unet1d.CONV_IMPLS)")
flags.DEFINE_list("weak_calls", ["separate"], "BID rows: 'separate' (a sampler call per policy) and/or 'stacked' "
                  "(both parameter sets in one call)")
flags.DEFINE_list("num_samples", ["15"], "BID rows: candidates N per policy")
flags.DEFINE_float("peak_gbps", 3350.0, "the card's memory bandwidth, GB/s (H100 SXM 3350, H200 4800)")
flags.DEFINE_string("trace_dir", "", "write a jax.profiler trace of the first row's fused rollout here")
flags.DEFINE_string("out", os.path.join("benchmarks", "results", "eval_throughput.json"), "rows file (merged)")
flags.DEFINE_list("devices", [], "device counts each row runs on, its E episodes sharded over the first n devices "
                  "(e.g. 1,2,4,8; empty: all of them); E is the total, so E = 1024 on 1 and 8 devices is the same "
                  "work spread thinner, and E = 1024 x n keeps 1024 per card")
flags.DEFINE_integer("compile_threads", 8, "programs compiled side by side before the first row is timed")


PRECISIONS = {"fp32": "float32", "bf16": "bfloat16"}
KEY = ("card", "policy", "decoder", "samples", "denoise", "E", "precision", "conv", "weak_call", "devices")
WEAK_CALLS = ("separate", "stacked")


def policy_name() -> str:
    """unet_released at Diffusion Policy's widths, unet_small at the shipped policy's, else unet_<widths>."""
    from aloha_jax.policies.diffusion import unet_size

    return "unet_" + unet_size(FLAGS.down_dims.split(","))


def make_policy(sampler: str, precision: str = "fp32", conv: str = "auto"):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from aloha_jax import policies
    from aloha_jax.data import normalize

    cfg = policies.default_config("diffusion")
    kind, k = sampler[:4], int(sampler[4:])
    cfg.sampler, cfg.num_inference_steps = kind, k
    cfg.down_dims = tuple(int(x) for x in FLAGS.down_dims.split(","))
    cfg.dtype, cfg.conv_impl = PRECISIONS[precision], conv
    rng = np.random.default_rng(0)
    obs = np.concatenate([rng.uniform(0, 512, (64, 4)), rng.uniform(-3, 3, (64, 1))], 1).astype(np.float32)
    act = rng.uniform(0, 512, (64, 2)).astype(np.float32)
    policy = policies.make(cfg, normalize.fit(obs, act), 2)
    batch = {"obs": jnp.asarray(obs[:2, None].repeat(2, 1)), "action": jnp.zeros((2, 16, 2)),
             "action_is_pad": jnp.zeros((2, 16), bool)}
    return policy, jax.jit(policy.init)(jax.random.PRNGKey(0), batch)  # one compile, not one per op


def steps_for(sampler: str) -> int:
    """Control steps a row's rollout runs: --steps at 10 denoising steps, fewer for more."""
    return max(2, round(FLAGS.steps * 10 / int(sampler[4:])))


def timed(fn, *args):
    import jax

    jax.block_until_ready(fn(*args))
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0


def denoiser_cost(policy, params, batch: int) -> tuple[float, float]:
    """(FLOPs, bytes) of one U-Net call on `batch` samples (episodes x candidates): XLA's counts
    (`benchmarks.flops`); the observation encoder of state policies is a reshape and adds nothing.
    FLOPs are the model's, the same for every `conv_impl`: counted on XLA's convolution (im2col's
    matmul also multiplies the padding's zeros); bytes are the row's own program's."""
    import jax.numpy as jnp

    from aloha_jax.policies.diffusion.model import _Net
    from benchmarks.flops import hlo_bytes, hlo_flops

    x = jnp.zeros((batch, policy.horizon, policy.action_size))
    t = jnp.zeros((batch,), jnp.int32)
    c = jnp.zeros((batch, policy.obs_horizon * 5))
    denoise = lambda net: (lambda p, x, t, c: net.apply(p, x, t, c, method=_Net.denoise))
    return (hlo_flops(denoise(policy.net.clone(conv_impl="nwc")), params, x, t, c),
            hlo_bytes(denoise(policy.net), params, x, t, c))


def policy_cost(policy, params, batch: int, planning_calls: int) -> tuple[float, float]:
    """(FLOPs, bytes) the policy spends in one rollout: `denoiser_cost` times the sampler's steps
    times the planning calls."""
    flops, nbytes = denoiser_cost(policy, params, batch)
    calls = len(policy.timesteps()) * planning_calls
    return flops * calls, nbytes * calls


def row_programs(env, policy, params, row: dict, shared: dict) -> dict:
    """One row's programs, traced and lowered, not yet compiled: {"lowered": {program: Lowered},
    "args": {program: its arguments}, ...} for the fused rollout, the policy's sampling alone,
    BID's selection alone, the physics alone and the host loop's two device calls (plan + act,
    env step). row: {"decoder", "e", "n" (BID's N), "weak_call", "steps"}; shared: programs rows
    have in common (the physics at one E, the sampling of one policy and batch), lowered once."""
    import jax
    import jax.numpy as jnp

    from aloha_jax import decoding
    from aloha_jax.eval import episode_keys, rollout

    e, steps = row["e"], row["steps"]
    dec = decoding.make(row["decoder"], policy, defaults={"num_samples": row["n"]})
    place, params = placement(row["devices"], params)
    keys = place(episode_keys(0, e))
    bid = isinstance(dec, decoding.BID)
    weak = policy if bid else None
    stack = bid and row["weak_call"] == "stacked"
    n = 2 * dec.num_samples if bid else 1  # samples per episode and planning call
    obs = place(jnp.zeros((e, policy.obs_horizon, 5)) + 256.0)
    state = jax.jit(jax.vmap(env.reset))(keys)
    act = place(jnp.full((e, 2), 256.0))
    ds = place(jax.vmap(lambda _: dec.init(2, policy.chunk_size))(jnp.arange(e)))
    plan = rollout.make_planner(policy, dec, weak, stack)
    calls = -(-steps // dec.replan_every)

    def physics(s):
        return jax.lax.scan(lambda s, _: (jax.vmap(env.step)(s, act), None), s, None, length=steps)[0].reward

    fns = {
        "fused": (rollout.make_rollout(env, policy, dec, rollout.RolloutSpec(num_steps=steps, weak_policy=weak, stack_weak=stack)),
                  (params, keys, jnp.float32(0.0), params if weak else None)),
        # the parts alone: one planning call's sampling on the same batch (x calls), and physics
        "sample": (jax.vmap(lambda h, k: policy.sample_chunk(params, h, k, n)), (obs, keys)),
        "physics": (physics, (state,)),
        # the host loop's device calls: the policy + decoder, then the env step (replan_every is 1
        # for these closed-loop decoders)
        "plan_act": (lambda d, h, k: jax.vmap(dec.act)(plan(params, params if weak else None, d, h, k)),
                     (ds, obs, keys)),
        "step": (jax.vmap(env.step), (state, act)),
    }
    if bid:  # the selection on random candidates [E, N, horizon, A] (x calls)
        cand = place(jax.random.normal(jax.random.PRNGKey(1), (e, dec.num_samples, policy.horizon, 2)))
        fns["select"] = (jax.vmap(dec.select), (cand, place(cand[:, ::-1]), place(cand[:, 0]), place(jnp.ones((e,), bool))))
    flops, nbytes = policy_cost(policy, params, e * n, calls)
    d = row["devices"]
    common = {"physics": (e, steps, d), "step": (e, d), "sample": (id(policy), e, n, d)}

    def lowered_once(k, f, a):
        if k not in common:
            return jax.jit(f).lower(*a)
        key = (k,) + common[k]
        if key not in shared:
            shared[key] = jax.jit(f).lower(*a)
        return shared[key]

    return {"lowered": {k: lowered_once(k, f, a) for k, (f, a) in fns.items()},
            "args": {k: a for k, (f, a) in fns.items()}, "samples": n, "calls": calls,
            "flops": flops, "bytes": nbytes, "keys": keys, "obs": obs, "state": state, "ds": ds, "place": place}


def placement(devices: int, params):
    """-> (place: an [E, ...] array (or pytree) sharded over the first `devices` devices along its
    episode axis, params replicated on them), as the evaluator places a sweep's episodes."""
    import jax
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

    mesh = Mesh(np.asarray(jax.devices()[:devices]), ("batch",))
    place = lambda x: jax.device_put(x, NamedSharding(mesh, P("batch")))
    return place, jax.device_put(params, NamedSharding(mesh, P()))


def time_row(p: dict, row: dict, trace: bool = False) -> dict:
    """Times one row's compiled programs (p["compiled"]) -> its columns; `trace`: first writes a
    `jax.profiler` trace of one fused call to --trace_dir."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    c, a, e, steps = p["compiled"], p["args"], row["e"], row["steps"]
    if trace:
        traced(lambda: c["fused"](*a["fused"]), FLAGS.trace_dir, f"fused rollout, {label(row)}")
    fused = timed(c["fused"], *a["fused"])
    t_pol = timed(c["sample"], *a["sample"]) * p["calls"]
    t_phys = timed(c["physics"], *a["physics"])
    t_sel = timed(c["select"], *a["select"]) * p["calls"] if "select" in c else 0.0
    fold = jax.jit(jax.vmap(jax.random.fold_in, in_axes=(0, None)))
    push = jax.jit(lambda h, o: jnp.concatenate([h[:, 1:], o[:, None]], axis=1))
    carry = [p["state"], p["obs"], p["ds"]]

    first = list(carry)  # each output goes back where the programs were compiled to take it
    like = lambda new, ref: jax.tree.map(lambda x, r: jax.device_put(x, r.sharding), new, ref)

    def host_step(t):  # actions to the host and back, one dispatch per call, as the reference
        s, h, ds = carry
        act, ds = c["plan_act"](ds, h, fold(p["keys"], t))
        s = c["step"](s, p["place"](jnp.asarray(np.asarray(act))))
        h = push(h, jnp.asarray(np.asarray(s.obs)))
        carry[:] = [like(x, r) for x, r in zip((s, h, ds), first)]

    host_steps = max(1, round(FLAGS.host_steps * steps / FLAGS.steps))
    host_step(0)  # the small helpers' compile
    t0 = time.perf_counter()
    for t in range(1, host_steps + 1):
        host_step(t)
    t_host = (time.perf_counter() - t0) * steps / host_steps
    return dict(fused=e * steps / fused, host=e * steps / t_host, pol=t_pol / fused, phys=t_phys / fused,
                sel=t_sel / fused, tflops=p["flops"] / fused / 1e12, gbps=p["bytes"] / fused / 1e9,
                step_s=fused / steps)


def regimes(rows: list[dict]) -> list[str]:
    """Lines saying how time per control step grows with E, N and denoising steps, and each
    group's regime: launch-bound where quadrupling the work at least halves the time per unit of
    work of the smaller run's worth (fixed costs dominate), else compute- or memory-bound after
    whichever of the peak FLOP rate or the peak bandwidth the largest run comes closer to."""
    out = []
    group = lambda r, *drop: tuple(v for k, v in sorted(r.items()) if k in
                                   {"decoder", "sampler", "precision", "conv", "weak_call", "n", "e", "devices"} - set(drop))
    for axis, work in (("e", lambda r: r["e"]), ("n", lambda r: r["n"]), ("sampler", lambda r: int(r["sampler"][4:]))):
        groups = {}
        for r in rows:
            if axis != "n" or r["decoder"] != "closed_loop":
                groups.setdefault(group(r, axis), []).append(r)
        for g in groups.values():
            g = sorted(g, key=work)
            if len(g) < 2 or work(g[0]) == work(g[-1]):
                continue
            lo, hi = g[0], g[-1]
            grow = work(hi) / work(lo)
            ratio = hi["step_s"] / lo["step_s"]
            flop, bw = hi["tflops"] / FLAGS.peak_tflops, hi["gbps"] / FLAGS.peak_gbps
            if ratio < grow / 2:
                regime = "launch-bound (fixed cost per step)"
            else:
                regime = "compute-bound" if not bw > flop else "memory-bound"
            name = f"{lo['decoder']} {lo['sampler']} {lo['precision']} {lo['conv']} {lo['weak_call']}"
            out.append(f"{name}: {axis} {work(lo)} -> {work(hi)} ({grow:.0f}x work): time per step x{ratio:.2f}; "
                       f"at {work(hi)}: {100 * flop:.1f}% of peak FLOP/s, {100 * bw:.1f}% of peak bandwidth -> {regime}")
    return out


def scaling(rows: list[dict]) -> list[str]:
    """Lines giving each multi-device row's speed-up over the same row (same E) on one device of
    this run, and its efficiency (speed-up / devices)."""
    same = lambda r: tuple(r[k] for k in ("decoder", "sampler", "precision", "conv", "weak_call", "n", "e"))
    one = {same(r): r["fused"] for r in rows if r["devices"] == 1}
    out = []
    for r in rows:
        if r["devices"] > 1 and same(r) in one:
            up = r["fused"] / one[same(r)]
            out.append(f"{label(r)}: {up:.2f}x one device's rate, efficiency {up / r['devices']:.2f}")
    return out


def write_rows(rows: list[dict]) -> None:
    """The timed rows as `--out`'s rows (merged by KEY with the file's other rows)."""
    from aloha_jax.policies.nets.unet1d import resolve_conv_impl
    from aloha_jax.utils import io

    name, commit = io.card(), io.git_commit()
    num = lambda x: x if x == x else None  # NaN (no count) -> null
    out = [{"card": name, "commit": commit, "policy": policy_name(), "decoder": r["decoder"], "samples": r["samples"],
            "denoise": r["sampler"], "E": r["e"], "precision": r["precision"], "conv": resolve_conv_impl(r["conv"]),
            "weak_call": r["weak_call"], "devices": r["devices"], "episode_steps_per_s": r["fused"],
            "min_per_cell": 1000 * 300 / r["fused"] / 60, "frac_peak": num(r["tflops"] / FLAGS.peak_tflops),
            "tflops": num(r["tflops"]), "gb_per_s": num(r["gbps"]), "policy_share": r["pol"],
            "physics_share": r["phys"], "select_share": r["sel"], "host_loop_steps_per_s": r["host"]} for r in rows]
    merge_rows(FLAGS.out, out, KEY)


def wanted_rows() -> list[dict]:
    """The rows the flags ask for, each {"decoder", "sampler", "e", "precision", "conv",
    "weak_call", "n", "steps"}; a UsageError names a bad flag."""
    from aloha_jax.policies.nets.unet1d import CONV_IMPLS

    for flag, valid in (("precisions", PRECISIONS), ("conv_impls", CONV_IMPLS), ("weak_calls", WEAK_CALLS)):
        bad = sorted(set(getattr(FLAGS, flag)) - set(valid))
        if bad:
            raise app.UsageError(f"--{flag}: unknown {bad}; valid: {list(valid)}")
    try:
        base = [(d, s, int(e)) for d in FLAGS.decoders for s in FLAGS.samplers for e in FLAGS.batches]
        if FLAGS.rows:
            base = [(d, s, int(e)) for d, s, e in (r.split(":") for r in FLAGS.rows)]
        ns = [int(n) for n in FLAGS.num_samples]
    except ValueError:
        raise app.UsageError(f"--rows must be decoder:sampler:E items and --num_samples integers, got "
                             f"{FLAGS.rows}, {FLAGS.num_samples}") from None
    bad = [s for _, s, _ in base if not (s[:4] in ("ddim", "ddpm") and s[4:].isdigit())]
    if bad:
        raise app.UsageError(f"--samplers / --rows: {bad} are not ddimK or ddpmK")
    counts = device_counts(FLAGS.devices)
    rows = []
    for prec in FLAGS.precisions:
        for conv in FLAGS.conv_impls:
            for d, s, e in base:
                bid = d.startswith("bid")
                for weak_call in (FLAGS.weak_calls if bid else [None]):
                    for n in (ns if bid else [None]):
                        rows += [dict(decoder=d, sampler=s, e=e, precision=prec, conv=conv, weak_call=weak_call,
                                      n=n, steps=steps_for(s), devices=k) for k in counts]
    bad = [(r["e"], r["devices"]) for r in rows if r["e"] % r["devices"]]
    if bad:
        raise app.UsageError(f"--batches / --rows: E must divide by the device count, got (E, devices) {bad}")
    return rows


def compile_all(specs) -> None:
    """Compiles every row's programs side by side (XLA compiles with the GIL released; tracing and
    lowering were Python and ran one at a time)."""
    from concurrent.futures import ThreadPoolExecutor

    t0 = time.perf_counter()
    unique = list({id(low): low for _, p in specs for low in p["lowered"].values()}.values())
    with ThreadPoolExecutor(max(1, FLAGS.compile_threads)) as pool:
        done = dict(zip(map(id, unique), pool.map(lambda low: low.compile(), unique)))
    for _, p in specs:
        p["compiled"] = {k: done[id(low)] for k, low in p["lowered"].items()}
    print(f"# {len(unique)} programs of {len(specs)} rows compiled in {time.perf_counter() - t0:.0f} s "
          f"({FLAGS.compile_threads} threads)", flush=True)


def label(r: dict) -> str:
    extra = f" N={r['n']} {r['weak_call']}" if r["n"] else ""
    return f"{r['decoder']} {r['sampler']} {r['precision']} {r['conv']} E={r['e']}{extra} on {r['devices']}"


def main(argv):
    del argv
    import jax

    import envs

    d = jax.devices()[0]
    print(f"# eval throughput, Push-T + Diffusion Policy (down_dims {FLAGS.down_dims}) on {d.platform}: "
          f"{getattr(d, 'device_kind', '')}, jax {jax.__version__}, {FLAGS.steps} steps per rollout at DDIM 10", flush=True)
    env = envs.load("pusht")
    wanted = wanted_rows()
    policies, specs, shared = {}, [], {}
    for row in wanted:
        key = (row["sampler"], row["precision"], row["conv"])
        if key not in policies:
            policies[key] = make_policy(*key)
        specs.append((row, row_programs(env, *policies[key], row, shared)))
    compile_all(specs)
    rows = []
    for i, (row, p) in enumerate(specs):
        try:
            rows.append(dict(row, samples=p["samples"], **time_row(p, row, trace=bool(FLAGS.trace_dir) and i == 0)))
        except Exception as err:  # e.g. out of device memory at the largest E: the other rows still run
            print(f"  ... {label(row)}: failed: {' '.join(str(err).split())[:400]}", flush=True)
            continue
        finally:
            del p["compiled"]  # the row's executables and buffers go before the next row runs
        r = rows[-1]
        write_rows([r])  # each row as it is timed: a run cut short keeps what it measured
        print(f"  ... {label(r)}: fused {r['fused']:,.0f} steps/s, host loop {r['host']:,.0f} "
              f"({r['fused'] / r['host']:.2f}x), shares policy {r['pol']:.2f} physics {r['phys']:.2f} "
              f"select {r['sel']:.2f}, {r['tflops']:.1f} TFLOP/s, {r['gbps']:.0f} GB/s", flush=True)
    print()
    print("| decoder | sampler | precision | conv | N, weak call | E | devices | fused episode-steps/s | min per 1000 x 300 cell | "
          "host loop steps/s | fused / host | policy | physics | select | TFLOP/s | % peak | GB/s |")
    print("|---|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        nw = f"{r['n']} + {r['n']}, {r['weak_call']}" if r["n"] else ""
        print(f"| {r['decoder']} | {r['sampler']} | {r['precision']} | {r['conv']} | {nw} | {r['e']} | {r['devices']} | {r['fused']:,.0f} | "
              f"{1000 * 300 / r['fused'] / 60:.2f} | {r['host']:,.0f} | {r['fused'] / r['host']:.2f} | {r['pol']:.2f} | "
              f"{r['phys']:.2f} | {r['sel']:.2f} | {r['tflops']:.1f} | {100 * r['tflops'] / FLAGS.peak_tflops:.1f} | "
              f"{r['gbps']:.0f} |")
    print()
    for line in regimes(rows) + scaling(rows):
        print(f"# {line}")


if __name__ == "__main__":
    cli.run(main)
