"""Generates expert demonstrations for an environment and reports the expert's success rate.

    python -m experiments.generate_demos --env=pusht --episodes=50 --workdir=DEMOS

Writes DEMOS/demos.npz (successful episodes), DEMOS/meta.json and DEMOS/summary.json; see WORKSPACE.md.
"""

from __future__ import annotations

import time

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_string("env", "pusht", "environment name (see envs.ALL_ENVS)")
flags.DEFINE_integer("episodes", 50, "episodes to attempt (kept: the successful ones)", lower_bound=1)
flags.DEFINE_string("workdir", None, "output folder", required=True)
flags.DEFINE_integer("seed", None, "first episode seed, the episode-seed set: episode i starts from utils.seeds.episode_seeds(seed, n)[i] (absent: 0)", lower_bound=0)
flags.DEFINE_integer("batch_size", None, "episodes simulated at once (absent: up to 64)", lower_bound=1)
flags.DEFINE_integer("max_steps", None, "steps per episode (absent: the task's episode_length)", lower_bound=1)
flags.DEFINE_string("env_config", "", "env config overrides 'key=value;key=value' (e.g. 'n_substeps=5;timestep=0.004')")
flags.DEFINE_string("expert_config", "", "overrides of the expert's settings 'key=value;key=value' "
                    "(aloha_jax.experts.tunables: e.g. insertion's 'grasp_height=0.004')")
flags.DEFINE_string("demonstrator", "scripted", "the expert's variability (aloha_jax.experts.demonstrator LEVELS, "
                    "PUSHT_LEVELS): scripted (the scripts, the greedy Push-T planner), varied, human (ALOHA: uneven "
                    "speed, hesitations, re-grasps; Push-T: pace and hesitations, two-sided approaches, detours and "
                    "corrections, overshoot and back-off, tremor)")
flags.DEFINE_bool("progress", True, "show progress (a bar on a terminal, lines otherwise)")
flags.DEFINE_string("obs_type", "state", "observation stored with each step (Push-T: state, keypoints, pixels, "
                    "pixels_agent_pos; ALOHA: state, qpos_object)")


def main(argv):
    del argv
    import numpy as np

    import envs
    from aloha_jax import experts
    from aloha_jax.data import demo_stats, demos
    from aloha_jax.utils import io
    from aloha_jax.utils.progress import Progress

    expert_config = cli.expert_overrides(FLAGS.env, FLAGS.expert_config)  # checked before anything loads
    env = envs.load(FLAGS.env, obs_type=FLAGS.obs_type, **cli.env_overrides(FLAGS.env, FLAGS.env_config))
    expert = experts.make(FLAGS.env, env, FLAGS.demonstrator, expert_config)
    max_steps = FLAGS.max_steps or int(env.config.episode_length)
    seed = FLAGS.seed or 0
    bar = Progress(FLAGS.episodes, f"{FLAGS.env} expert", unit="ep", enabled=FLAGS.progress)

    def progress(done, successes):
        bar.update_to(done, success=f"{successes}/{done}")

    t0, commit = time.time(), io.git_commit()  # the code that makes the demos, not HEAD at the end
    arrays, counts = demos.collect(env, expert, seed, FLAGS.episodes,
                                   min(FLAGS.batch_size or 64, FLAGS.episodes), max_steps, progress)
    bar.close()
    summary = demos.summary(FLAGS.env, counts)
    meta = {
        "env": FLAGS.env, "env_config": env.config.to_dict(), "expert": type(expert).__name__,
        "expert_config": experts.tunables(expert), "demonstrator": FLAGS.demonstrator,
        "strategy_names": list(expert.STRATEGIES), "seed": seed, "max_steps": max_steps,
        "phase_names": list(getattr(expert, "PHASES", ())),
        "kept_episodes": counts["successes"], "kept_steps": int(len(arrays.get("action", []))),
        "nan_failures": counts["nan_failures"], "wall_s": round(time.time() - t0, 2),
        "command": cli.command(), "git_commit": commit,
    }
    if FLAGS.env == "pusht" and counts["successes"]:
        meta["statistics"] = demo_stats.pusht(arrays)
    demos.write(FLAGS.workdir, arrays, meta, summary)
    lo, hi = summary["success_ci95"]
    print(f"{FLAGS.env}: expert success {summary['successes']}/{summary['episodes']} = "
          f"{summary['success_rate']:.3f} (95% CI {lo:.3f}-{hi:.3f}); kept {counts['successes']} episodes, "
          f"{meta['kept_steps']} steps -> {FLAGS.workdir}  [{meta['wall_s']:.0f} s]")
    if counts["successes"]:
        per = np.bincount(arrays["episode_strategy"], minlength=len(expert.STRATEGIES))
        print("strategies of kept episodes: " + ", ".join(f"{n} {c}" for n, c in zip(expert.STRATEGIES, per)))
    if "statistics" in meta:
        st = meta["statistics"]
        print(f"episode length {st['length_mean']:.1f} +- {st['length_std']:.1f} steps (a person's set: "
              f"{st['human_set']['length_mean']:.1f}), pauses {st['pause_fraction']:.3f} of steps, path "
              f"{st['path_length_mean']:.0f} px, {st['pushes_per_episode']:.1f} pushes per episode, contact entropy "
              f"{st['contact_entropy_bits']:.2f} bits, orbit-direction entropy {st['orbit_direction_entropy_bits']:.2f} bits")
    return 0


if __name__ == "__main__":
    cli.run(main)
