"""Evaluation: `rollout` (the fused decoder -> noise -> env.step loop, one jit over episodes),
`evaluator` (compiled rollouts reused over batches, seeds and settings; a run folder's
evaluation), `sweep` (decoder x setting x noise grids), `sweep_job` (a sweep from its config, results written), `report` (summaries with 95% intervals,
tables, CSV / JSON, plots)."""

from aloha_jax.eval.evaluator import (Episodes, Evaluator, episode_keys, evaluate, evaluate_run, progress_interval,
                                      run_episodes, train_seed_overlap)
from aloha_jax.eval.report import format_summary, summarize
from aloha_jax.eval.rollout import RolloutSpec, make_rollout
from aloha_jax.eval.sweep import Grid, Hooks, robustness_settings, sweep

__all__ = ["Episodes", "Evaluator", "Grid", "Hooks", "RolloutSpec", "episode_keys", "evaluate", "evaluate_run", "format_summary", "make_rollout",
           "progress_interval", "robustness_settings", "run_episodes", "summarize", "sweep", "train_seed_overlap"]
