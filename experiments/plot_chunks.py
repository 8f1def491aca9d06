"""K_t over an episode of an adaptive policy (the paper's Figures 4 and 6), and the chosen K per
reward stage over many episodes.

    python -m experiments.plot_chunks --policy=RUN --episodes=100 --workdir=OUT

Rolls out --episodes episodes of the run with the adaptive gate (one fused jit, `record=True`),
writes OUT/chunk_sizes.png (K_t and the reward over --traces episodes, the task's stages
shaded: the first successful ones, else the first ones) and OUT/chunk_sizes.json ({"config",
"git_commit", "representative": {"episode", "success", "chunk_size" [T], "reward" [T]} (the
first of them), "traces": [the same per drawn episode], "by_stage": {stage: {"steps", K:
fraction}}}). A stage is the env's reward at that step (ALOHA:
0..4; Push-T: coverage rounded down to tenths); steps after an episode's first success are left
out, as the episode has stopped there.
"""

from __future__ import annotations

import os

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_string("policy", None, "a run folder of an adaptive policy (policy.chunk_sizes set)", required=True)
flags.DEFINE_string("decoder", "adaptive", "decoder whose chunk sizes are recorded (adaptive or frozenK)")
flags.DEFINE_integer("episodes", 100, "episodes rolled out", lower_bound=1)
flags.DEFINE_integer("seed", None, "first episode seed, the episode-seed set: episode i starts from "
                     "utils.seeds.episode_seeds(seed, n)[i] (absent: the policy run's eval.seed, disjoint from the demos')",
                     lower_bound=0)
flags.DEFINE_integer("max_steps", None, "steps per episode (absent: the task's episode_length)", lower_bound=1)
flags.DEFINE_integer("traces", 3, "episodes whose K_t is drawn", lower_bound=1)
flags.DEFINE_string("workdir", None, "output folder", required=True)
flags.DEFINE_bool("progress", True, "show progress (a bar on a terminal, lines otherwise)")


def main(argv):
    del argv
    import numpy as np

    from aloha_jax import decoding, runs
    from aloha_jax.eval import report
    from aloha_jax.utils import io

    config, env, policy, params, step = runs.load(FLAGS.policy)
    if not policy.sizes:
        raise ValueError(f"--policy={FLAGS.policy} has no chunk-size head (policy.chunk_sizes is empty)")
    dec = decoding.make(FLAGS.decoder, policy)
    if not isinstance(dec, (decoding.Gate, decoding.OpenLoop)):  # the decoders whose state keeps K
        raise ValueError(f"--decoder={FLAGS.decoder} keeps no chunk size; use adaptive or frozenK")
    commit = io.git_commit()  # before the rollouts: the code that runs them, not HEAD at the end
    steps = FLAGS.max_steps or int(env.config.episode_length)
    seed = config.eval.seed if FLAGS.seed is None else FLAGS.seed
    res = cli.recorded_rollout(env, policy, dec, params, steps, FLAGS.episodes, seed, FLAGS.decoder, FLAGS.progress)
    k, reward, success = np.asarray(res["chunk_size"]), np.asarray(res["reward"]), np.asarray(res["success"]) > 0.5
    order = np.r_[np.flatnonzero(success), np.flatnonzero(~success)]  # solved ones first
    traces = []
    for e in order[:FLAGS.traces]:
        end = int(res["steps_to_success"][e])
        traces.append({"episode": int(e), "success": bool(success[e]), "chunk_size": k[e, :end].tolist(),
                       "reward": reward[e, :end].round(4).tolist()})
    rep = traces[0]["episode"]
    stages = report.chunk_sizes_by_stage(k, reward, np.asarray(res["steps_to_success"]), policy.sizes)
    report.plot_chunk_sizes(traces, policy.sizes, os.path.join(FLAGS.workdir, "chunk_sizes.png"),
                            f"{config.env}: K_t of {FLAGS.decoder}")
    io.write_result(os.path.join(FLAGS.workdir, "chunk_sizes.json"), {
        "config": {"policy": FLAGS.policy, "policy_step": int(step), "env": config.env, "decoder": FLAGS.decoder,
                   "episodes": FLAGS.episodes, "seed": seed, "max_steps": steps, "sizes": list(policy.sizes)},
        "git_commit": commit, "card": io.card(), "success_rate": float(success.mean()),
        "representative": traces[0], "traces": traces, "by_stage": stages})
    print(f"{config.env}: {success.sum()}/{FLAGS.episodes} solved; representative episode {rep}")
    for s, d in stages.items():
        print(f"  stage {s}: {d['steps']} steps, " + ", ".join(f"K={size}: {d[str(size)]:.2f}" for size in policy.sizes))
    return 0


if __name__ == "__main__":
    cli.run(main)
