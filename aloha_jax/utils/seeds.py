"""Episode seeds: the one map from a run's seed to its episodes' seeds, shared by the demos an
expert makes (`data.demos`) and the episodes a policy is evaluated on (`eval`), so that episode
i of seed S starts from the same state in both."""

from __future__ import annotations

import numpy as np


def episode_seeds(seed: int, episodes: int) -> np.ndarray:
    """Distinct per-episode seeds derived from one run seed: [episodes] uint32; episode i's
    depends only on (seed, i), not on how many are drawn."""
    return np.random.SeedSequence(seed).generate_state(episodes).astype(np.uint32)
