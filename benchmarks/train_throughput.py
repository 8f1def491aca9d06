"""Training throughput of the jitted update: steps/s, samples/s, achieved TFLOP/s and the fraction
of the card's matmul peak, for each policy model in float32 and bfloat16 compute (same run; the
ratio column is against the float32 row of the same model).

    python -m benchmarks.train_throughput --models=act_image,act_state,dp_state,dp_image --batches=8,64,256 --peak_tflops=790

Batches are synthetic arrays of the models' real shapes (ALOHA: 480x640 top camera + 14-D joint
state, 14-D actions, chunk 100; Push-T: 96x96 pixels + agent position or the 5-D state), so no
dataset is needed; the update is the one experiments.train runs (AdamW, clipping, EMA), with the
dataset on the device and each batch gathered inside the jitted update (no host batch assembly),
and FLOPs are XLA's own count for one update (`benchmarks.flops.hlo_flops`); MFU is the achieved
FLOP rate over `--peak_tflops`. Rows are merged, by card, policy, batch and precision, into `--out`
(benchmarks/results/train_throughput.json).

`--devices=1,2,4,8` times each row on the first n devices of the host, the batch (the total)
sharded over them as experiments.train shards it, and prints each multi-device row's speed-up
over the same row on one device of this run and its efficiency (speed-up / devices).
"""

from __future__ import annotations

import os
import time

from absl import app, flags

from benchmarks.rows import device_counts, merge_rows, traced
from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_list("models", ["act_image", "act_state", "dp_state"], "models to time")
flags.DEFINE_list("dtypes", ["float32", "bfloat16"], "compute dtypes")
flags.DEFINE_list("batches", ["0"], "batch sizes per model (0: the model's default)")
flags.DEFINE_integer("calls", 5, "timed jit calls (each steps_per_call updates)")
flags.DEFINE_integer("steps_per_call", 10, "updates per jit call")
flags.DEFINE_float("peak_tflops", 790.0, "the card's dense bf16 matmul peak, TFLOP/s (790: what a large bf16 matmul reaches on an H100 / H200)")
flags.DEFINE_float("peak_gbps", 3350.0, "the card's memory bandwidth, GB/s (H100 SXM 3350, H200 4800): the "
                   "parameter-traffic floor's rate")
flags.DEFINE_string("conv_impl", "auto", "the U-Net's convolution (policies.diffusion config conv_impl; auto: ncw "
                    "on a GPU, im2col on the CPU)")
flags.DEFINE_string("trace_dir", "", "write a jax.profiler trace of one jitted call of each row under this folder "
                    "and print its device time by kernel kind")
flags.DEFINE_bool("small", False, "tiny shapes (a CPU smoke run)")
flags.DEFINE_list("devices", [], "device counts each row runs on, its batch sharded over the first n devices "
                  "(e.g. 1,2,4,8; empty: all of them); the batch is the total, so it must divide by each count")
flags.DEFINE_string("out", os.path.join("benchmarks", "results", "train_throughput.json"), "rows file (merged)")

KEY = ("card", "policy", "batch", "precision", "conv", "devices")
PRECISION = {"float32": "fp32", "bfloat16": "bf16"}

# model -> (policy, policy overrides, obs spec {key: (shape, dtype)} or (shape, dtype), action size, batch)
MODELS = {
    "act_image": ("act", {"dec_layers": 7}, {"qpos": ((14,), "float32"), "top": ((480, 640, 3), "uint8")}, 14, 8),
    "act_state": ("act", {"dec_layers": 7}, ((35,), "float32"), 14, 64),
    "dp_state": ("diffusion", {}, ((5,), "float32"), 2, 256),
    "dp_image": ("diffusion", {}, {"agent_pos": ((2,), "float32"), "pixels": ((96, 96, 3), "uint8")}, 2, 64),
}


def build(model: str, dtype: str, batch_size: int = 0, conv_impl: str = "", devices: int = 0):
    """-> (a Trainer of `model` on synthetic data over the first `devices` devices (0: all), its batch)."""
    import jax
    import numpy as np

    from aloha_jax import policies, train
    from aloha_jax.data import dataset, normalize

    name, over, spec, action_size, batch = MODELS[model]
    cfg = policies.default_config(name)
    cfg.update(over)
    cfg.dtype = dtype
    if name == "diffusion":
        cfg.conv_impl = conv_impl or FLAGS.conv_impl
    if FLAGS.small:
        if name == "act":
            cfg.update(dict(d_model=32, ff_dim=64, heads=2, enc_layers=1, dec_layers=1, cvae_layers=1, horizon=10,
                            action_horizon=10))
        else:
            cfg.update(dict(down_dims=(16, 32), step_embed_dim=16, groups=4))
        small = lambda s: tuple(min(d, 32) if len(s) == 3 and i < 2 else d for i, d in enumerate(s))
        spec = ({k: (small(s), t) for k, (s, t) in spec.items()} if isinstance(spec, dict) else (small(spec[0]), spec[1]))
        batch = 4
    batch = batch_size or batch
    n = max(4 * batch, 256)
    rng = np.random.default_rng(0)

    def make(shape, dt):
        if dt == "uint8":
            return rng.integers(0, 256, (n,) + shape).astype(np.uint8)
        return rng.normal(size=(n,) + shape).astype(np.float32)

    obs = {k: make(*v) for k, v in spec.items()} if isinstance(spec, dict) else make(*spec)
    action = rng.normal(size=(n, action_size)).astype(np.float32)
    norm = normalize.fit(obs, action, cfg.norm_mode)
    policy = policies.make(cfg, norm, action_size)
    data = dataset.from_arrays(obs, action, np.array([n // 2, n]), policy.obs_horizon, policy.horizon)
    tc = train.default_config()
    tc.update(dict(batch_size=batch, steps_per_call=FLAGS.steps_per_call, log_every=FLAGS.steps_per_call,
                   ckpt_every=FLAGS.steps_per_call, num_steps=FLAGS.steps_per_call * 1000))
    return train.Trainer(tc, policy, data, devices=jax.devices()[:devices] if devices else None), batch


def policy_name(model: str, config) -> str:
    """The row's policy: the model, for the diffusion models with the U-Net's size
    (`policies.size` of the policy config it ran), e.g. dp_state_unet_released; `--small` ACT
    rows end in _small."""
    from aloha_jax import policies

    size = policies.size(config.to_dict())
    return f"{model}_unet_{size['unet']}" if "unet" in size else model + ("_small" if FLAGS.small else "")


def traffic_floor_bytes(state) -> int:
    """The least memory traffic of one update's parameter-sized work, in bytes: the whole train
    state (parameters, EMA, optimiser moments) read and written once, and the gradients written by
    the backward pass and read by the optimiser. Activations are left out, so the update cannot
    take less than this over the card's bandwidth, whatever its FLOPs."""
    import jax

    nbytes = lambda tree: sum(x.nbytes for x in jax.tree.leaves(tree))
    return 2 * nbytes(state) + 2 * nbytes(state.params)


def time_model(model: str, dtype: str, batch_size: int = 0, devices: int = 0):
    import jax

    from aloha_jax.policies.nets.unet1d import resolve_conv_impl
    from benchmarks.flops import hlo_flops

    trainer, batch = build(model, dtype, batch_size, devices=devices)
    state = trainer.init_state()
    params = sum(x.size for x in jax.tree.leaves(state.params))
    floor_bytes = traffic_floor_bytes(state)
    # one update (see benchmarks.flops), its epoch order drawn inside as a lone step does; the
    # model's FLOPs, counted on XLA's convolution for the U-Net (im2col's matmul also multiplies
    # the padding's zeros)
    counted = build(model, dtype, batch_size, "nwc", devices)[0] if MODELS[model][0] == "diffusion" else trainer
    flops_step = hlo_flops(lambda s, d: counted._one(s, d, None), state, counted.data)
    state, m = trainer.update(state)  # warm up
    jax.block_until_ready(m)
    t0 = time.perf_counter()
    for _ in range(FLAGS.calls):
        state, m = trainer.update(state)
    jax.block_until_ready(m)
    dt = time.perf_counter() - t0
    if FLAGS.trace_dir:
        traced(lambda: trainer.update(state)[1], os.path.join(FLAGS.trace_dir, f"{model}_{dtype}_{batch}"),
               f"jitted call ({FLAGS.steps_per_call} updates), {model} {dtype} batch {batch}")
    steps = FLAGS.calls * FLAGS.steps_per_call
    tflops = flops_step * steps / dt / 1e12
    conv = resolve_conv_impl(trainer.policy.config.conv_impl) if "conv_impl" in trainer.policy.config else None
    return {"model": model, "policy": policy_name(model, trainer.policy.config), "dtype": dtype, "batch": batch, "conv": conv,
            "devices": trainer.mesh.size,
            "params_M": params / 1e6, "steps_s": steps / dt,
            "samples_s": steps * batch / dt, "tflops": tflops, "gflop_step": flops_step / 1e9, "loss": float(m["loss"]),
            "floor_ms": 1e3 * floor_bytes / (FLAGS.peak_gbps * 1e9),
            "mfu_at_floor": flops_step * FLAGS.peak_gbps * 1e9 / floor_bytes / (FLAGS.peak_tflops * 1e12)}


def write_rows(rows: list[dict]) -> None:
    """The timed rows as `--out`'s rows (merged by KEY with the file's other rows)."""
    from aloha_jax.utils import io

    name, commit = io.card(), io.git_commit()
    finite = lambda x: x if x == x else None  # a backend without a FLOP count: null, not NaN, in the JSON
    mfu = lambda r: finite(r["tflops"] / FLAGS.peak_tflops)
    merge_rows(FLAGS.out, [{"card": name, "commit": commit, "policy": r["policy"],
                            "batch": r["batch"], "precision": PRECISION[r["dtype"]], "steps_per_s": r["steps_s"],
                            "mfu": mfu(r), "conv": r["conv"], "gflop_step": r["gflop_step"], "params_M": r["params_M"],
                            "floor_ms": r["floor_ms"], "peak_gbps": FLAGS.peak_gbps,
                            "mfu_at_floor": finite(r["mfu_at_floor"]), "devices": r["devices"]} for r in rows], KEY)


def scaling(rows: list[dict]) -> list[str]:
    """Each multi-device row's speed-up over the same model, precision and batch on one device of
    this run, and its efficiency (speed-up / devices)."""
    same = lambda r: (r["model"], r["dtype"], r["batch"])
    one = {same(r): r["steps_s"] for r in rows if r["devices"] == 1}
    return [f"{r['model']} {r['dtype']} batch {r['batch']} on {r['devices']} devices: "
            f"{r['steps_s'] / one[same(r)]:.2f}x one device's rate, efficiency {r['steps_s'] / one[same(r)] / r['devices']:.2f}"
            for r in rows if r["devices"] > 1 and same(r) in one]


def main(argv):
    del argv
    import jax

    d = jax.devices()[0]
    print(f"# train throughput on {d.platform}: {getattr(d, 'device_kind', '')}, jax {jax.__version__}, "
          f"{len(jax.devices())} device(s), peak {FLAGS.peak_tflops} TFLOP/s")
    bad = sorted(set(FLAGS.models) - set(MODELS)) or sorted(set(FLAGS.dtypes) - set(PRECISION))
    if bad:
        raise app.UsageError(f"--models / --dtypes: unknown {bad}; valid: {sorted(MODELS)}, {sorted(PRECISION)}")
    try:
        batches = [int(b) for b in FLAGS.batches]
    except ValueError:
        raise app.UsageError(f"--batches must be integers, got {FLAGS.batches}") from None
    counts = device_counts(FLAGS.devices)
    rows = []
    for model in FLAGS.models:
        for b in batches:
            for dtype in FLAGS.dtypes:
                for k in counts:
                    try:
                        r = time_model(model, dtype, b, k)
                    except Exception as err:  # e.g. out of device memory at the largest batch: the rest still run
                        print(f"  ... {model} {dtype} batch {b} on {k} devices: failed: {str(err).splitlines()[0][:200]}",
                              flush=True)
                        continue
                    rows.append(r)
                    write_rows([r])  # each row as it is timed: a run cut short keeps what it measured
                    print(f"  ... {model} {dtype} batch {r['batch']} on {k} devices: {r['steps_s']:.1f} steps/s, "
                          f"{r['tflops']:.1f} TFLOP/s", flush=True)
    print()
    print("| model | compute | batch | devices | params (M) | GFLOP/step | steps/s | samples/s | TFLOP/s | % of peak "
          "| x float32 | floor ms | % of peak at the floor |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        ref = next((x for x in rows if x["model"] == r["model"] and x["batch"] == r["batch"]
                    and x["devices"] == r["devices"] and x["dtype"] == "float32"), r)
        print(f"| {r['model']} | {r['dtype']} | {r['batch']} | {r['devices']} | {r['params_M']:.1f} | {r['gflop_step']:.2f} | {r['steps_s']:.1f} | "
              f"{r['samples_s']:,.0f} | {r['tflops']:.2f} | {100 * r['tflops'] / FLAGS.peak_tflops:.2f} | "
              f"{r['steps_s'] / ref['steps_s']:.2f} | {r['floor_ms']:.2f} | {100 * min(r['mfu_at_floor'], 1):.1f} |")
    for line in scaling(rows):
        print(line)


if __name__ == "__main__":
    cli.run(main)
