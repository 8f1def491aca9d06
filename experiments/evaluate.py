"""Rolls a trained policy out in the batched env and reports success with a 95% interval.

    python -m experiments.evaluate --policy=RUN --workdir=OUT --episodes=1000

The run's eval.decoder by default (open-loop chunks for Diffusion Policy, temporal ensembling for
ACT); writes OUT/eval.json ({"config", "policy", "git_commit", "summary"}) atomically and reads
nothing but the run folder. `--init_from=DEMOS` starts the episodes from a dataset's stored
initial states instead (OUT/eval_init_from.json).
"""

from __future__ import annotations

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_string("policy", None, "a run folder written by experiments.train (or experiments.export)", required=True)
flags.DEFINE_string("workdir", None, "output folder for eval.json", required=True)
flags.DEFINE_integer("episodes", None, "episodes (absent: the run config's eval.episodes)", lower_bound=1)
flags.DEFINE_integer("batch_size", None, "episodes per jitted rollout (absent: the config's eval.batch_size)",
                     lower_bound=1)
flags.DEFINE_integer("seed", None, "first episode seed, the episode-seed set: episode i starts from utils.seeds.episode_seeds(seed, n)[i] (absent: the config's eval.seed)",
                     lower_bound=0)
flags.DEFINE_string("decoder", "", "decoder (default: the config's eval.decoder)")
flags.DEFINE_enum("weights", "", ["", "ema", "params"], "ema or params (default: the config's eval.weights)")
flags.DEFINE_integer("step", None, "checkpoint step (absent: the latest)", lower_bound=0)
flags.DEFINE_string("init_from", "", "a demos folder: start episode i from its episode i's initial object state "
                    "(e.g. the training demos, against fresh resets: how much the policy generalises)")
flags.DEFINE_bool("progress", True, "show progress (a bar on a terminal, lines otherwise)")


def main(argv):
    del argv
    from aloha_jax import eval as evaluation
    from aloha_jax import runs

    overrides = {k: getattr(FLAGS, k) for k in ("episodes", "batch_size", "seed", "decoder", "weights")}
    s = evaluation.evaluate_run(FLAGS.policy, FLAGS.workdir, overrides, step=FLAGS.step, init_from=FLAGS.init_from,
                                progress=FLAGS.progress)
    print(evaluation.format_summary(runs.read_config(FLAGS.policy).env, s))
    return 0


if __name__ == "__main__":
    cli.run(main)
