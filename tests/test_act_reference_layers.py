"""ACT's layers as the released code and LeRobot compute them, the options that select them
(backbone_norm, position_2d, layer_norm_eps), and the defaults that keep our earlier runs as
they were. Expected values were computed with lerobot 0.6.1 (torch 2.11, torchvision 0.26):
ACTSinusoidalPositionEmbedding2d(4) on a 2 x 3 map, and torchvision's FrozenBatchNorm2d."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aloha_jax import policies
from aloha_jax.policies.nets import resnet
from aloha_jax.policies.nets import transformer as tf
from tests.test_policies_train import make, synthetic

# lerobot.policies.act.modeling_act.ACTSinusoidalPositionEmbedding2d(4)(zeros(1, 1, 2, 3)), [h*w, 8]
LEROBOT_POS_2x3 = np.array([
    [0.0000013, -1.0, 0.0314107, 0.9995065, 0.8660257, -0.4999994, 0.0209424, 0.9997807],
    [0.0000013, -1.0, 0.0314107, 0.9995065, -0.8660247, -0.5000011, 0.0418756, 0.9991228],
    [0.0000013, -1.0, 0.0314107, 0.9995065, -0.0000017, 1.0, 0.0627905, 0.9980267],
    [-0.0000027, 1.0, 0.0627905, 0.9980267, 0.8660257, -0.4999994, 0.0209424, 0.9997807],
    [-0.0000027, 1.0, 0.0627905, 0.9980267, -0.8660247, -0.5000011, 0.0418756, 0.9991228],
    [-0.0000027, 1.0, 0.0627905, 0.9980267, -0.0000017, 1.0, 0.0627905, 0.9980267]], np.float32)


def test_normalized_sine_table_is_lerobots_and_acts():
    table = tf.sinusoidal_2d(2, 3, 8, normalize=True)
    np.testing.assert_allclose(table, LEROBOT_POS_2x3, atol=2e-6)
    assert np.abs(tf.sinusoidal_2d(2, 3, 8) - LEROBOT_POS_2x3).max() > 0.5  # the raw-position table differs


def test_frozen_batch_norm_is_torchvisions_and_stays_frozen():
    bn = resnet.FrozenBatchNorm()
    params = {"params": {"scale": jnp.array([1.5, -0.5, 2.0]), "bias": jnp.array([0.1, 0.2, -0.3]),
                         "running_mean": jnp.array([0.5, -1.0, 0.0]), "running_var": jnp.array([4.0, 0.25, 1e-4])}}
    x = jnp.array([[1.0, 2.0, 3.0], [-1.0, 0.0, 0.5]])
    # torchvision.ops.misc.FrozenBatchNorm2d with these buffers on the same [2, 3] inputs
    expected = np.array([[0.4749995, -2.7999399, 571.7776], [-1.0249987, -0.79998, 95.04626]], np.float32)
    np.testing.assert_allclose(bn.apply(params, x), expected, rtol=1e-6)
    grads = jax.grad(lambda p: bn.apply(p, x).sum())(params)
    assert all(float(jnp.abs(g).max()) == 0.0 for g in jax.tree.leaves(grads))  # no gradient reaches them
    old = {"backbone": {"FrozenBatchNorm_0": {"scale": jnp.ones(2)}, "Conv_0": {"kernel": jnp.ones(2)}}}
    new = jax.tree.map(lambda v: v * 0.9, old)  # what weight decay does to every leaf
    kept = resnet.keep_frozen(old, new)
    assert float(kept["backbone"]["FrozenBatchNorm_0"]["scale"][0]) == 1.0
    assert float(kept["backbone"]["Conv_0"]["kernel"][0]) == pytest.approx(0.9)


def test_defaults_are_the_earlier_networks():
    """Runs trained before these options load as they were: raw positions, flax's LayerNorm
    epsilon, GroupNorm. (That each option reaches the network, tests/test_lerobot_policies.py
    shows: with either of the earlier values, or without frozen BatchNorm, LeRobot's actions are
    not matched.)"""
    d = policies.default_config("act")
    assert (d.backbone_norm, d.position_2d, d.layer_norm_eps) == ("group", "sine", 1e-6)


@pytest.mark.parametrize("over, message", [
    ({"backbone_norm": "batch"}, "act backbone_norm 'batch'; valid: ['group', 'frozen_batch']"),
    ({"position_2d": "learned"}, "act position_2d 'learned'; valid: ['sine', 'sine_normalized']"),
    ({"layer_norm_eps": 0.0}, "act layer_norm_eps 0.0 must be > 0"),
])
def test_bad_options_are_refused(over, message):
    obs, action, ends = synthetic()
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        make("act", obs, action, ends, **over)
