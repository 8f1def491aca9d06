"""Control steps per second of an env: MJX (batched, jitted) vs MuJoCo C (vs gym-pusht).

    python -m benchmarks.env_throughput [--env=pusht] [--batches=1024,4096,16384] [--steps=200]
    python -m benchmarks.env_throughput --env=aloha_transfer_cube --batches=1024,4096 --obs_types=state

Rows:
  mjx        envs.load(env) under vmap + lax.scan, random actions, one jit; the whole control
             step (10 physics substeps, reward, observation) is counted.
  mujoco_c   mujoco.rollout of the same MJCF on all CPU threads, a control step's physics steps
             counted as one control step (bare physics: no reward, no observation; Push-T: no PD agent update).
  gym_pusht  gym-pusht 0.1.8 (pymunk) in a gymnasium AsyncVectorEnv, one process per core,
             random actions (only where gym-pusht is installed, i.e. on CPU machines).
The ratio column is each row's throughput over the MuJoCo C row's of the same env and physics
config (`--variants` get their own MuJoCo C row). Every MJX row is compiled before any row is
timed, so that no timing shares the CPU with a compile.
"""

from __future__ import annotations

import os
import time

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_string("env", "pusht", "environment name (envs.ALL_ENVS)")
flags.DEFINE_list("batches", ["1024", "4096", "16384"], "MJX batch sizes")
flags.DEFINE_list("obs_types", ["state", "pixels"], "observation types timed for MJX")
flags.DEFINE_integer("steps", 100, "control steps per timed MJX run")
flags.DEFINE_integer("c_batch", 4096, "episodes for the MuJoCo C reference")
flags.DEFINE_integer("c_steps", 20, "control steps for the MuJoCo C reference")
flags.DEFINE_integer("gym_steps", 200, "vector steps for gym-pusht")
flags.DEFINE_integer("pixel_batch_limit", 16384, "largest batch timed for pixel observations")
flags.DEFINE_bool("gym", True, "also time gym-pusht where it is importable")
flags.DEFINE_string("env_config", "", "env overrides for every row, MuJoCo C included: "
                    "'key=value;key=value', e.g. 'solver_iterations=2;ls_iterations=4'")
flags.DEFINE_list("variants", [], "extra rows (MJX at --variant_batch, state obs, and MuJoCo C) with "
                  "env overrides as key=value;key=value (e.g. 'n_substeps=10;timestep=0.002')")
flags.DEFINE_integer("variant_batch", 0, "MJX batch of the --variants rows (0: the largest of --batches)")
flags.DEFINE_bool("c", True, "time the MuJoCo C reference rows")


def action_range(env):
    """Random actions for timing: Push-T targets anywhere in the workspace; ALOHA joint targets
    within 0.5 rad of the start pose (targets across the full joint ranges make the servos
    slam the arms and the physics diverge) and any gripper command."""
    import jax
    import jax.numpy as jnp

    if not hasattr(env, "action_low"):
        return jnp.full((env.action_size,), 50.0), jnp.full((env.action_size,), 460.0)
    start = jax.jit(env.reset)(jax.random.PRNGKey(0)).obs[: env.action_size]
    is_grip = (jnp.arange(env.action_size) % 7) == 6
    low = jnp.where(is_grip, 0.0, jnp.maximum(env.action_low, start - 0.5))
    high = jnp.where(is_grip, 1.0, jnp.minimum(env.action_high, start + 0.5))
    return low, high


def compile_mjx(obs_type: str, batch: int, steps: int, **overrides):
    """Compiles `steps` control steps of `batch` envs (one jit) and returns a function that runs
    it once to warm up, then times one run: () -> control steps/s."""
    import jax
    import jax.numpy as jnp

    import envs

    env = envs.load(FLAGS.env, obs_type=obs_type, **{**cli.env_overrides(FLAGS.env, FLAGS.env_config), **overrides})
    low, high = action_range(env)

    def run(rng):
        state = jax.vmap(env.reset)(jax.random.split(rng, batch))

        def body(carry, t):
            state, rng = carry
            rng, k = jax.random.split(rng)
            action = jax.random.uniform(k, (batch, env.action_size), minval=low, maxval=high)
            state = jax.vmap(env.step)(state, action)
            # Reduce the observation too, or XLA would drop its computation as unused.
            obs_sum = sum(jnp.sum(x.astype(jnp.float32)) for x in jax.tree.leaves(state.obs))
            return (state, rng), state.reward.mean() + 1e-9 * obs_sum

        (state, _), rewards = jax.lax.scan(body, (state, rng), jnp.arange(steps))
        return rewards.sum() + jnp.sum(state.done)

    fn = jax.jit(run).lower(jax.random.PRNGKey(0)).compile()

    def timed() -> float:
        jax.block_until_ready(fn(jax.random.PRNGKey(0)))  # warm up
        t0 = time.perf_counter()
        jax.block_until_ready(fn(jax.random.PRNGKey(1)))
        return batch * steps / (time.perf_counter() - t0)

    return timed


def time_mujoco_c(batch: int, control_steps: int, **overrides) -> tuple[float, int]:
    import mujoco
    import numpy as np
    from mujoco import rollout

    import envs

    import jax

    env = envs.load(FLAGS.env, **{**cli.env_overrides(FLAGS.env, FLAGS.env_config), **overrides})
    model = env.mj_model
    nthread = os.cpu_count() or 1
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    rng = np.random.default_rng(0)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.zeros((batch, mujoco.mj_stateSize(model, spec)))
    qpos0 = np.asarray(jax.jit(jax.vmap(lambda k: env.reset(k).data.qpos))(
        jax.random.split(jax.random.PRNGKey(0), batch)))
    d = mujoco.MjData(model)
    for i in range(batch):
        d.qpos[:] = qpos0[i]
        d.qvel[:] = 0
        if FLAGS.env == "pusht":  # agent heading for the block at 100-300 px/s
            heading = d.qpos[0:2] - d.qpos[3:5]
            d.qvel[3:5] = heading / (np.linalg.norm(heading) + 1e-9) * rng.uniform(100, 300)
        mujoco.mj_getState(model, d, state0[i], spec)
    nstep = env.n_substeps * control_steps
    # The MJX rows' random actions as actuator controls, held for a control step (ALOHA);
    # Push-T has no actuators.
    control = None
    if model.nu:
        low, high = action_range(env)
        actions = rng.uniform(np.asarray(low), np.asarray(high), (batch * control_steps, env.action_size))
        ctrl = np.asarray(jax.jit(jax.vmap(env.ctrl_from_action))(actions.astype(np.float32)))
        control = np.repeat(ctrl.reshape(batch, control_steps, model.nu), env.n_substeps, axis=1)
    rollout.rollout(model, datas, state0[:64], None if control is None else control[:64], nstep=nstep)
    t0 = time.perf_counter()
    rollout.rollout(model, datas, state0, control, nstep=nstep, persistent_pool=True)
    return batch * control_steps / (time.perf_counter() - t0), nthread


def time_gym_pusht(steps: int) -> tuple[float, int] | None:
    try:
        import gym_pusht  # noqa: F401
        import gymnasium as gym
    except ImportError:
        return None
    import numpy as np

    n = os.cpu_count() or 1
    vec = gym.vector.AsyncVectorEnv([lambda: gym.make("gym_pusht/PushT-v0", obs_type="state")] * n)
    vec.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        vec.step(rng.uniform(50, 460, (n, 2)))
    t0 = time.perf_counter()
    for _ in range(steps):
        vec.step(rng.uniform(50, 460, (n, 2)))
    rate = n * steps / (time.perf_counter() - t0)
    vec.close()
    return rate, n


def print_table(rows: list[dict]) -> None:
    """Rows of every env, each with its ratio to the MuJoCo C row of the same env and config."""
    c_rate = {(r["env"], r["config"]): r["rate"] for r in rows if r["impl"] == "mujoco_c"}
    print("| env | impl | obs | physics | batch | where | control steps/s | x MuJoCo C |")
    print("|---|---|---|---|---:|---|---:|---:|")
    order = {"mujoco_c": 0, "mjx": 1, "gym_pusht": 2}
    for r in sorted(rows, key=lambda r: (r["env"], not r["config"].startswith("default"), r["config"], order[r["impl"]], r["batch"])):
        ref = c_rate.get((r["env"], r["config"]))
        ratio = f"{r['rate'] / ref:.2f}" if ref else "-"
        print(f"| {r['env']} | {r['impl']} | {r['obs']} | {r['config']} | {r['batch']} | {r['where']} | {r['rate']:,.0f} | {ratio} |")


def main(argv):
    del argv
    measure()


def progress(what: str, batch: int, result: str) -> None:
    """One row's line as it is timed: '  ... ENV WHAT batch B: RESULT'."""
    print(f"  ... {FLAGS.env} {what} batch {batch}: {result}", flush=True)


def failed(e: Exception) -> str:
    return f"failed ({type(e).__name__}: {str(e)[:120]})"


def time_rows(compiled, config, variants, row) -> list[dict]:
    """Times the MuJoCo C references, then the compiled MJX rows, then gym-pusht -> table rows."""
    import jax

    device = jax.devices()[0]
    rows = []
    if FLAGS.c:
        # the default config's reference only beside default-config MJX rows
        for cfg, overrides in ([(config, {})] if FLAGS.batches else []) + variants:
            rate, nthread = time_mujoco_c(FLAGS.c_batch, FLAGS.c_steps, **overrides)
            rows.append(row("mujoco_c", "state(bare)", FLAGS.c_batch, f"{nthread} threads", cfg, rate))
            progress(f"mujoco_c {cfg}", FLAGS.c_batch, f"{rate:,.0f} control steps/s")
    for obs_type, b, cfg, timed in compiled:
        try:
            rate = timed()
        except Exception as e:
            progress(f"mjx {obs_type} {cfg}", b, failed(e))
            continue
        rows.append(row("mjx", obs_type, b, device.platform, cfg, rate))
        progress(f"mjx {obs_type} {cfg}", b, f"{rate:,.0f} control steps/s")
    if FLAGS.gym and FLAGS.env == "pusht":
        g = time_gym_pusht(FLAGS.gym_steps)
        if g is not None:
            rows.append(row("gym_pusht", "state", g[1], f"{g[1]} processes", config, g[0]))
    return rows


def measure():
    import jax

    import envs

    base = cli.env_overrides(FLAGS.env, FLAGS.env_config)
    variants = [(v, cli.env_overrides(FLAGS.env, v)) for v in FLAGS.variants]
    device = jax.devices()[0]
    env = envs.load(FLAGS.env, **base)  # for the physics step named in every row's label
    step = f"{env.mj_model.opt.timestep * 1000:g} ms x {env.n_substeps}"
    config = f"{FLAGS.env_config or 'default'} ({step})"
    print(f"# {FLAGS.env} env throughput on {device.platform}: {getattr(device, 'device_kind', '')}, "
          f"{os.cpu_count()} CPU threads, jax {jax.__version__}, env_config {config}")
    row = lambda impl, obs, b, where, cfg, rate: dict(env=FLAGS.env, impl=impl, obs=obs, batch=b, where=where,
                                                        config=cfg, rate=rate, device=getattr(device, "device_kind", ""))
    # Compile every MJX row first: nothing is timed while this process still compiles.
    mjx_rows = []
    for obs_type in FLAGS.obs_types:
        for b in map(int, FLAGS.batches):
            if obs_type.startswith("pixels") and b > FLAGS.pixel_batch_limit:
                continue
            mjx_rows.append((obs_type, b, config, {}))
    vb = FLAGS.variant_batch or max(map(int, FLAGS.batches or ["4096"]))
    mjx_rows += [("state", vb, name, overrides) for name, overrides in variants]
    compiled = []
    for obs_type, b, cfg, overrides in mjx_rows:
        try:
            compiled.append((obs_type, b, cfg, compile_mjx(obs_type, b, FLAGS.steps, **overrides)))
        except Exception as e:  # e.g. out of device memory for big pixel batches
            progress(f"mjx {obs_type} {cfg}", b, failed(e))
    rows = time_rows(compiled, config, variants, row)
    print()
    print_table(rows)
    gym_rows = [r for r in rows if r["impl"] == "gym_pusht"]
    mjx_state = [r["rate"] for r in rows if r["impl"] == "mjx" and r["obs"] == "state"]
    if gym_rows and mjx_state:
        print(f"\nbest MJX state / gym-pusht: {max(mjx_state) / gym_rows[0]['rate']:.2f}x")


if __name__ == "__main__":
    cli.run(main)
