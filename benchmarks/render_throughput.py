"""Camera throughput on ALOHA: env-steps/s and frames/s of pixel observations, the render inside
the jitted, vmapped env step, against gym-aloha's way in the same run.

    python -m benchmarks.render_throughput --cameras=1,3 --sizes=84x84,224x224,480x640 --batches=1,64,1024,4096

Rows:
  warp       envs.load(task, obs_type="pixels_agent_pos", renderer="warp"): E episodes under
             vmap + lax.scan, one jit; each control step = 10 physics substeps + kinematics +
             BVH refit + one ray-traced image per camera (envs.cameras).
  classic    the same env with renderer="classic" (mujoco.Renderer per episode from a callback).
  reference  gym-aloha's way: MuJoCo C physics (mj_step x 10) and mujoco.Renderer per camera, one
             episode at a time in a Python loop on one CPU thread (E = 1).
  policy:D   with --policy (a trained image-policy run): its fused evaluation with decoder D,
             policy + decoder + env + renderer in one jit, E episodes (episode-steps/s).
Cameras: 1 = top; 3 = top + both wrists. `--train_batches` adds how a training batch's images
are best had: rendered from stored states in the step, or gathered from images stored with the
demos. Each row's ratio is its env-steps/s over the reference
row's of the same cameras and size. Rows are merged by key into
benchmarks/results/render_throughput.json (`card`, `impl`, `cameras`, `size`, `E`,
`env_steps_per_s`, `frames_per_s`, `commit`; fused rows also `compile_s`, the seconds from
tracing to the first result), each row as soon as it is timed. The OpenGL rows render off-screen through
MUJOCO_GL (osmesa unless set; egl on a GPU machine).
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("MUJOCO_GL", "osmesa")  # before mujoco is imported

from absl import app, flags

from benchmarks.rows import merge_rows, traced
from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_string("env", "aloha_transfer_cube", "ALOHA task")
flags.DEFINE_list("cameras", ["1", "3"], "camera counts: 1 = top, 3 = top + left/right wrist")
flags.DEFINE_list("sizes", ["84x84", "224x224", "480x640"], "image sizes HxW")
flags.DEFINE_list("batches", ["1", "64", "1024", "4096"], "episode batch sizes E")
flags.DEFINE_list("impls", ["warp", "reference"], "rows: warp, classic, reference")
flags.DEFINE_integer("steps", 10, "control steps per timed rollout")
flags.DEFINE_integer("ref_steps", 20, "control steps timed for the reference")
flags.DEFINE_float("max_pixels", 4e9, "skip rows whose E x cameras x pixels exceeds this (memory)")
flags.DEFINE_list("train_batches", [], "also time a training batch's images (3 cameras, each of --sizes): "
                  "rendered from B states against gathered from stored images, for these B (e.g. 8,16,64)")
flags.DEFINE_string("policy", None, "also time the fused evaluation of this trained image-policy run folder (decoder, "
                    "env, renderer and policy in one jit) at each E of --batches")
flags.DEFINE_list("policy_decoders", ["temporal_ensemble", "open_loop"], "decoders timed with --policy")
flags.DEFINE_string("trace_dir", "", "also trace one timed rollout of every fused row into TRACE_DIR/<impl>_<cameras>cam_<size>_E<E> "
                    "and print where its device time went")
flags.DEFINE_string("out", os.path.join("benchmarks", "results", "render_throughput.json"), "rows file")

CAMERA_SETS = {1: ("top",), 3: ("top", "left_wrist", "right_wrist")}


def time_fused(impl: str, cams: tuple, size: tuple, e: int) -> tuple[float, float]:
    """(env-steps/s, seconds to compile) of E episodes, FLAGS.steps control steps in one jit
    (compiled before timing)."""
    import jax

    import envs

    env = envs.load(FLAGS.env, obs_type="pixels_agent_pos", cameras=cams, image_size=size, renderer=impl)

    def rollout(keys):
        state = jax.vmap(env.reset)(keys)
        target = state.obs["agent_pos"]

        def step(s, _):
            s = jax.vmap(env.step)(s, target)
            return s, s.obs["pixels"]["top"][:, 0, 0, 0]

        state, _ = jax.lax.scan(step, state, None, length=FLAGS.steps)
        return jax.tree.map(lambda x: x.sum(), state.obs["pixels"])

    keys = jax.random.split(jax.random.PRNGKey(0), e)
    t0 = time.perf_counter()
    fn = jax.jit(rollout).lower(keys).compile()
    jax.block_until_ready(fn(keys))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(fn(keys))
    sps = e * FLAGS.steps / (time.perf_counter() - t0)
    if FLAGS.trace_dir:
        tag = f"{impl}_{len(cams)}cam_{size[0]}x{size[1]}_E{e}"
        traced(lambda: fn(keys), os.path.join(FLAGS.trace_dir, tag), f"rollout ({tag}, {FLAGS.steps} steps)")
    return sps, compile_s


def time_reference(cams: tuple, size: tuple) -> float:
    """gym-aloha's loop: C physics and mujoco.Renderer, one episode, one thread."""
    import mujoco

    import envs
    from envs.aloha.constants import CAMERAS

    env = envs.load(FLAGS.env)
    m = env.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    renderer = mujoco.Renderer(m, *size)
    option = mujoco.MjvOption()
    option.geomgroup[3] = 1
    ids = [m.camera(CAMERAS[c]).id for c in cams]
    t0 = time.perf_counter()
    for _ in range(FLAGS.ref_steps):
        for _ in range(env.n_substeps):
            mujoco.mj_step(m, d)
        for cam in ids:
            renderer.update_scene(d, camera=cam, scene_option=option)
            renderer.render()
    rate = FLAGS.ref_steps / (time.perf_counter() - t0)
    renderer.close()
    return rate


def time_train_batch(size: tuple, b: int) -> tuple[float, float]:
    """Seconds to get B training samples' three camera images: rendered from B stored states in
    one jitted call, against gathered from a stored uint8 image array of 20,000 steps."""
    import jax
    import jax.numpy as jnp

    import envs
    from envs.aloha.constants import CAMERAS
    from envs.cameras import Cameras

    env = envs.load(FLAGS.env)
    data = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), b)).data
    cams = Cameras(env.mj_model, [CAMERAS[c] for c in CAMERA_SETS[3]], size, backend="warp")
    stored = jnp.zeros((20_000, 3, *size, 3), jnp.uint8)
    idx = jnp.arange(b) * 97
    out = []
    for fn, args in ((jax.jit(jax.vmap(cams)), (data,)), (jax.jit(lambda a, i: a[i]), (stored, idx))):
        jax.block_until_ready(fn(*args))
        t0 = time.perf_counter()
        for _ in range(3):
            jax.block_until_ready(fn(*args))
        out.append((time.perf_counter() - t0) / 3)
    return out[0], out[1]


def time_policy(path: str, name: str, e: int) -> dict:
    """A row of the fused image-policy evaluation: E episodes of the run in `path`, decoder `name`,
    FLAGS.steps control steps in one jit (compiled before timing)."""
    import jax

    from aloha_jax import decoding, runs
    from aloha_jax.eval import episode_keys, rollout

    _, env, policy, params, _ = runs.load(path)
    run = rollout.make_rollout(env, policy, decoding.make(name, policy), rollout.RolloutSpec(num_steps=FLAGS.steps))
    keys = episode_keys(0, e)
    fn = jax.jit(run).lower(params, keys).compile()
    jax.block_until_ready(fn(params, keys))
    t0 = time.perf_counter()
    jax.block_until_ready(fn(params, keys))
    h, w = env.config.image_size
    return dict(impl=f"policy:{name}", cameras=len(env.config.cameras), size=f"{h}x{w}", E=e,
                env_steps_per_s=e * FLAGS.steps / (time.perf_counter() - t0), policy=os.path.basename(os.path.normpath(path)))


def _ratio(rate: float, ref: float) -> float | None:
    """rate / ref, None where the reference did not run (JSON has no NaN)."""
    return rate / ref if ref == ref else None


def _fmt(ratio: float | None) -> str:
    return "n/a" if ratio is None else f"{ratio:.2f}"


def main(argv):
    del argv
    import jax

    from aloha_jax.utils import io

    try:
        counts = [int(c) for c in FLAGS.cameras]
        sizes = [tuple(int(v) for v in s.lower().split("x")) for s in FLAGS.sizes]
        batches = [int(e) for e in FLAGS.batches]
    except ValueError:
        raise app.UsageError(f"--cameras, --batches must be integers and --sizes HxW, got "
                             f"{FLAGS.cameras}, {FLAGS.batches}, {FLAGS.sizes}") from None
    if any(c not in CAMERA_SETS for c in counts) or any(len(s) != 2 or min(s) < 1 for s in sizes) or min(batches) < 1:
        raise app.UsageError(f"--cameras in {list(CAMERA_SETS)}, --sizes HxW >= 1, --batches >= 1")
    bad = sorted(set(FLAGS.impls) - {"warp", "classic", "reference"})
    if bad:
        raise app.UsageError(f"--impls: unknown {bad}; valid: warp, classic, reference")
    name, commit = io.card(), io.git_commit()

    def save(r: dict) -> None:
        """Merges one finished row into --out, so that a run cut short keeps what it timed."""
        r.update(card=name, commit=commit, frames_per_s=r["env_steps_per_s"] * r["cameras"])
        merge_rows(FLAGS.out, [r], ("card", "impl", "cameras", "size", "E"))

    print(f"# render throughput, {FLAGS.env}, on {name}, jax {jax.__version__}, {FLAGS.steps} steps per rollout",
          flush=True)
    rows = []
    for n in counts:
        for size in sizes:
            cams, tag = CAMERA_SETS[n], f"{size[0]}x{size[1]}"
            ref = float("nan")

            def record(impl: str, e: int, sps: float, **extra) -> None:
                r = dict(impl=impl, cameras=n, size=tag, E=e, env_steps_per_s=sps, ratio=_ratio(sps, ref), **extra)
                save(r)
                rows.append(r)
                print(f"  ... {impl} {n} cam {tag} E={e}: {sps:,.0f} env-steps/s ({_fmt(r['ratio'])}x reference)",
                      flush=True)

            if "reference" in FLAGS.impls:
                try:
                    ref = time_reference(cams, size)
                    record("reference", 1, ref)
                except Exception as err:  # no OpenGL on this machine: the other rows still run
                    print(f"  ... reference {n} cam {tag}: failed: {str(err).splitlines()[0][:200]}", flush=True)
            for impl in [i for i in FLAGS.impls if i != "reference"]:
                for e in batches:
                    if e * n * size[0] * size[1] > FLAGS.max_pixels:
                        continue
                    try:
                        sps, compile_s = time_fused(impl, cams, size, e)
                        record(impl, e, sps, compile_s=compile_s)
                    except Exception as err:  # e.g. out of memory at the largest E: the other rows still run
                        print(f"  ... {impl} {n} cam {tag} E={e}: failed: {str(err).splitlines()[0][:200]}", flush=True)
    if FLAGS.policy:
        refs = {(r["cameras"], r["size"]): r["env_steps_per_s"] for r in rows if r["impl"] == "reference"}
        for dec in FLAGS.policy_decoders:
            for e in batches:
                r = time_policy(FLAGS.policy, dec, e)
                r["ratio"] = _ratio(r["env_steps_per_s"], refs.get((r["cameras"], r["size"]), float("nan")))
                print(f"  ... {r['impl']} ({r['policy']}) {r['cameras']} cam {r['size']} E={e}: "
                      f"{r['env_steps_per_s']:,.0f} env-steps/s", flush=True)
                save(r)
                rows.append(r)
    if FLAGS.train_batches:
        print()
        print("| training batch: 3 cameras at | B | render from states, ms | gather stored images, ms |")
        print("|---|---:|---:|---:|")
        for size in sizes:
            for b in (int(x) for x in FLAGS.train_batches):
                render, gather = time_train_batch(size, b)
                print(f"| {size[0]}x{size[1]} | {b} | {1000 * render:.1f} | {1000 * gather:.2f} |", flush=True)
    print()
    print("| impl | cameras | size | E | env-steps/s | frames/s | x reference |")
    print("|---|---:|---|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['impl']} | {r['cameras']} | {r['size']} | {r['E']} | {r['env_steps_per_s']:,.0f} | "
              f"{r['frames_per_s']:,.0f} | {_fmt(r['ratio'])} |")


if __name__ == "__main__":
    cli.run(main)
