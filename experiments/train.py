"""Trains a policy on stored demonstrations, then evaluates it.

    python -m experiments.train --config=experiments/configs/pusht_diffusion.py --workdir=RUN
    python -m experiments.train --config=experiments/configs/pusht_diffusion.py:runlocal --workdir=RUN

Override any config entry with --config.key=value (e.g. --config.train.num_steps=5000). Running
again on the same workdir resumes from its latest checkpoint. Reads the demos in config.dataset
(writing nothing there) and writes RUN/config.json, norm_stats.npz, checkpoints/, metrics.jsonl,
tensorboard/ and eval.json (see WORKSPACE.md). Across hosts, one process each (docs/reproduce.md):
add `--coordinator=HOST0:PORT --num_processes=N --process_id=i` and a --workdir every host sees;
the batch is sharded over every host's devices, every process saves its part of the checkpoints
(orbax) and process 0 writes the rest.
"""

from __future__ import annotations

from absl import flags
from ml_collections import config_flags

from experiments import cli

FLAGS = flags.FLAGS
cli.distributed_flags()
config_flags.DEFINE_config_file("config", None, "experiment config file[:options]", lock_config=True)
flags.DEFINE_string("workdir", None, "run folder", required=True)
flags.DEFINE_bool("progress", True, "show a progress bar")
flags.mark_flag_as_required("config")


def dataset_digest(config) -> dict:
    """{"dataset_sha256": the digest of the dataset's demos.npz}, or {} for a config without one."""
    from aloha_jax.data import demos

    digest = demos.digest(config.dataset) if config.get("dataset") else None
    return {"dataset_sha256": digest} if digest else {}


def main(argv):
    del argv
    from aloha_jax import eval as evaluation
    from aloha_jax import runs, train
    from aloha_jax.utils import distributed

    config = FLAGS.config
    env, data, norm, policy, seeds = train.build(config, FLAGS.workdir)
    trainer = train.Trainer(config.train, policy, data)
    writes = distributed.is_main()  # every process trains and evaluates; one writes the run's files
    # Every process has read the folder (a resumed run's statistics) before process 0 writes it.
    distributed.sync("train: run folder read")
    extra = dict(train_episode_seeds=[int(s) for s in seeds], command=cli.command(), **dataset_digest(config))
    meta = runs.write(FLAGS.workdir, config, norm, **extra) if writes else runs.describe(config, **extra)
    meta = {k: v for k, v in meta.items() if k != "train_episode_seeds"}  # the checkpoints' copy stays small
    state = trainer.run(FLAGS.workdir, meta, progress=FLAGS.progress)
    print(f"trained {int(state.step)} steps -> {FLAGS.workdir}")
    if config.eval.episodes > 0:
        # The same progress flag on every process: it is part of the compiled rollout.
        summary = evaluation.evaluate_run(FLAGS.workdir, FLAGS.workdir, progress=FLAGS.progress)
        if writes:
            train.log_eval(FLAGS.workdir, int(state.step), summary)
            print(evaluation.format_summary(config.env, summary))
    return 0


if __name__ == "__main__":
    cli.run(main)
