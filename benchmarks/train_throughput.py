"""Training throughput of the jitted update: steps/s, samples/s, achieved TFLOP/s and the fraction
of the card's matmul peak, for each policy model in float32 and bfloat16 compute (same run; the
ratio column is against the float32 row of the same model).

    python -m benchmarks.train_throughput --models=act_image,act_state,dp_state,dp_image --peak_tflops=790

Batches are synthetic arrays of the models' real shapes (ALOHA: 480x640 top camera + 14-D joint
state, 14-D actions, chunk 100; Push-T: 96x96 pixels + agent position or the 5-D state), so no
dataset is needed; the update is the one experiments.train runs (AdamW, clipping, EMA), and FLOPs
are XLA's own count for the compiled update.
"""

from __future__ import annotations

import time

from absl import app, flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_list("models", ["act_image", "act_state", "dp_state"], "models to time")
flags.DEFINE_list("dtypes", ["float32", "bfloat16"], "compute dtypes")
flags.DEFINE_integer("batch_size", 0, "batch (0: each model's default)")
flags.DEFINE_integer("calls", 5, "timed jit calls (each steps_per_call updates)")
flags.DEFINE_integer("steps_per_call", 10, "updates per jit call")
flags.DEFINE_float("peak_tflops", 790.0, "the card's dense bf16 matmul peak, TFLOP/s (790: what a large bf16 matmul reaches on an H100 / H200)")
flags.DEFINE_bool("small", False, "tiny shapes (a CPU smoke run)")

# model -> (policy, policy overrides, obs spec {key: (shape, dtype)} or (shape, dtype), action size, batch)
MODELS = {
    "act_image": ("act", {"dec_layers": 7}, {"qpos": ((14,), "float32"), "top": ((480, 640, 3), "uint8")}, 14, 8),
    "act_state": ("act", {"dec_layers": 7}, ((35,), "float32"), 14, 64),
    "dp_state": ("diffusion", {}, ((5,), "float32"), 2, 256),
    "dp_image": ("diffusion", {}, {"agent_pos": ((2,), "float32"), "pixels": ((96, 96, 3), "uint8")}, 2, 64),
}


def build(model: str, dtype: str):
    import numpy as np

    from aloha_jax import policies, train
    from aloha_jax.data import dataset, normalize

    name, over, spec, action_size, batch = MODELS[model]
    cfg = policies.default_config(name)
    cfg.update(over)
    cfg.dtype = dtype
    if FLAGS.small:
        if name == "act":
            cfg.update(dict(d_model=32, ff_dim=64, heads=2, enc_layers=1, dec_layers=1, cvae_layers=1, horizon=10,
                            action_horizon=10))
        else:
            cfg.update(dict(down_dims=(16, 32), step_embed_dim=16, groups=4))
        small = lambda s: tuple(min(d, 32) if len(s) == 3 and i < 2 else d for i, d in enumerate(s))
        spec = ({k: (small(s), t) for k, (s, t) in spec.items()} if isinstance(spec, dict) else (small(spec[0]), spec[1]))
        batch = 4
    batch = FLAGS.batch_size or batch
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
    return train.Trainer(tc, policy, data), batch


def time_model(model: str, dtype: str):
    import jax

    from benchmarks.flops import hlo_flops

    trainer, batch = build(model, dtype)
    state = trainer.init_state()
    params = sum(x.size for x in jax.tree.leaves(state.params))
    flops_step = hlo_flops(trainer._one, state, trainer.data)  # one update (see benchmarks.flops)
    state, m = trainer.update(state)  # warm up
    jax.block_until_ready(m)
    t0 = time.perf_counter()
    for _ in range(FLAGS.calls):
        state, m = trainer.update(state)
    jax.block_until_ready(m)
    dt = time.perf_counter() - t0
    steps = FLAGS.calls * FLAGS.steps_per_call
    tflops = flops_step * steps / dt / 1e12
    return {"model": model, "dtype": dtype, "batch": batch, "params_M": params / 1e6, "steps_s": steps / dt,
            "samples_s": steps * batch / dt, "tflops": tflops, "gflop_step": flops_step / 1e9, "loss": float(m["loss"])}


def main(argv):
    del argv
    import jax

    d = jax.devices()[0]
    print(f"# train throughput on {d.platform}: {getattr(d, 'device_kind', '')}, jax {jax.__version__}, "
          f"{len(jax.devices())} device(s), peak {FLAGS.peak_tflops} TFLOP/s")
    rows = []
    for model in FLAGS.models:
        if model not in MODELS:
            raise app.UsageError(f"unknown model {model!r}; valid: {sorted(MODELS)}")
        for dtype in FLAGS.dtypes:
            r = time_model(model, dtype)
            rows.append(r)
            print(f"  ... {model} {dtype}: {r['steps_s']:.1f} steps/s, {r['tflops']:.1f} TFLOP/s", flush=True)
    print()
    print("| model | compute | batch | params (M) | GFLOP/step | steps/s | samples/s | TFLOP/s | % of peak | x float32 |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        ref = next((x for x in rows if x["model"] == r["model"] and x["dtype"] == "float32"), r)
        print(f"| {r['model']} | {r['dtype']} | {r['batch']} | {r['params_M']:.1f} | {r['gflop_step']:.2f} | {r['steps_s']:.1f} | "
              f"{r['samples_s']:,.0f} | {r['tflops']:.2f} | {100 * r['tflops'] / FLAGS.peak_tflops:.2f} | "
              f"{r['steps_s'] / ref['steps_s']:.2f} |")


if __name__ == "__main__":
    cli.run(main)
