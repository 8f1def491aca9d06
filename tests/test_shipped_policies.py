"""The policies shipped in experiments/policies/: each loads from its folder alone, carries a
card with its measured success, and plays as its card says on a handful of unseen episodes."""

from __future__ import annotations

import os

import pytest

from aloha_jax import eval as evaluation

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FOLDER = os.path.join(ROOT, "experiments", "policies")
# name -> (episodes, metric, the card's 95% interval of that metric, slack). The episodes here are
# the card's first ones (seeds from 100000), so their mean sits inside the interval up to a
# slack of about 3 standard errors for so few episodes (Push-T coverage per episode spreads
# about 0.3: the strong policy's first 8 average 0.48), still apart from the weak partner's.
SHIPPED = {
    "pusht_dp": (8, "mean_max_coverage", (0.703, 0.786), 0.3),
    "pusht_dp_weak": (8, "mean_max_coverage", (0.112, 0.163), 0.1),
    "act_transfer_cube": (8, "mean_max_reward", (3.162, 3.528), 0.6),
    "act_transfer_cube_weak": (8, "mean_max_reward", (1.667, 1.853), 0.6),
}


def test_every_shipped_policy_is_listed_and_small():
    assert sorted(os.listdir(FOLDER)) == sorted(SHIPPED)
    size = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(FOLDER) for f in fs)
    assert size <= 40e6, f"{size / 1e6:.1f} MB shipped"


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_policy_plays_as_its_card_says(name, tmp_path):
    episodes, metric, (lo, hi), slack = SHIPPED[name]
    card = open(os.path.join(FOLDER, name, "README.md")).read()
    assert "Measured success" in card and "python -m experiments." in card
    s = evaluation.evaluate_run(os.path.join(FOLDER, name), str(tmp_path), {"episodes": episodes, "batch_size": episodes})
    assert s["episodes"] == episodes and s["seed"] == 100_000 and s["train_seed_overlap"] == 0
    assert s["nan_episodes"] == 0 and lo - slack <= s[metric] <= hi + slack, (metric, s[metric])
    assert os.listdir(tmp_path) == ["eval.json"]  # nothing written into the shipped folder
