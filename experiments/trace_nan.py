"""What the episodes whose physics blew up (NaN) commanded, beside the finite ones.

    python -m experiments.trace_nan --policy=RUN --decoder=adaptive --episodes=200 --out=OUT.json

Rolls out --episodes episodes of the run (one fused jit, `record=True`, episode seeds from
--seed) and writes OUT.json: {"config", "git_commit", "card", "nan_episodes", "nan" and
"finite": the mean of `aloha_jax.eval.diagnose.MEASURES` over each kind, "episodes": per-episode
rows}. ALOHA only: its joint targets are checked against the actuators' control ranges.
"""

from __future__ import annotations

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_string("policy", None, "a run folder of an ALOHA policy", required=True)
flags.DEFINE_string("decoder", "open_loop", "decoder to roll out (decoding.make's names)")
flags.DEFINE_integer("episodes", 200, "episodes rolled out", lower_bound=1)
flags.DEFINE_integer("seed", None, "first episode seed, the episode-seed set: episode i starts from "
                     "utils.seeds.episode_seeds(seed, n)[i] (absent: the policy run's eval.seed, disjoint from the demos')",
                     lower_bound=0)
flags.DEFINE_string("out", None, "JSON file to write", required=True)
flags.DEFINE_bool("progress", True, "show progress (a bar on a terminal, lines otherwise)")


def main(argv):
    del argv
    import numpy as np

    from aloha_jax import decoding, runs
    from aloha_jax.eval import diagnose
    from aloha_jax.utils import io
    from envs.aloha.constants import ARM_INDEX

    commit, card = io.git_commit(), io.card()  # before the rollouts: the code that runs them
    config, env, policy, params, step = runs.load(FLAGS.policy)
    if not config.env.startswith("aloha_"):
        raise ValueError(f"--policy={FLAGS.policy} is a {config.env} policy; trace_nan checks ALOHA's joint targets")
    dec = decoding.make(FLAGS.decoder, policy)
    steps = int(env.config.episode_length)
    seed = config.eval.seed if FLAGS.seed is None else FLAGS.seed
    res = cli.recorded_rollout(env, policy, dec, params, steps, FLAGS.episodes, seed, f"trace {FLAGS.decoder}",
                               FLAGS.progress)
    joints = np.asarray(ARM_INDEX)  # the joint targets; the grippers' commands are 0..1 by construction
    trace = diagnose.nan_trace(res["action"], res["state"], np.asarray(res["nan"]) > 0, env.action_low,
                               env.action_high, joints, float(env.dt))
    io.write_result(FLAGS.out, {
        "config": {"policy_run": FLAGS.policy, "policy_step": int(step), "env": config.env, "decoder": FLAGS.decoder,
                   "episodes": FLAGS.episodes, "seed": seed, "steps": steps, "command": cli.command()},
        "git_commit": commit, "card": card, "nan_episodes": trace["nan"]["episodes"], **trace})
    for kind in ("nan", "finite"):
        s = trace[kind]
        print(f"{kind}: {s['episodes']} episodes" + "".join(
            f", {k} {s[k]:.3f}" for k in diagnose.MEASURES if s[k] is not None))


if __name__ == "__main__":
    cli.run(main)
