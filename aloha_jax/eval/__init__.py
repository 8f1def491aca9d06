"""Evaluation: `rollout` (the fused decoder -> noise -> env.step loop, one jit over episodes),
`evaluator` (compiled rollouts reused over batches, seeds and settings; a run folder's
evaluation), `sweep` (decoder x setting x noise grids), `report` (summaries with 95% intervals,
tables, CSV / JSON, plots)."""

from aloha_jax.eval.evaluator import (Evaluator, episode_keys, evaluate, evaluate_run, progress_interval,
                                      run_episodes, train_seed_overlap)
from aloha_jax.eval.report import format_summary, summarize
from aloha_jax.eval.rollout import make_rollout
from aloha_jax.eval.sweep import robustness_settings, sweep

__all__ = ["Evaluator", "episode_keys", "evaluate", "evaluate_run", "format_summary", "make_rollout",
           "progress_interval", "robustness_settings", "run_episodes", "summarize", "sweep", "train_seed_overlap"]
