"""LeRobot policies in our modules, proven on LeRobot's own outputs: small random-weight
LeRobot models saved by LeRobot's save_pretrained, with the inputs and LeRobot's outputs
recorded (tests/data/lerobot/make_fixtures.py, run with lerobot 0.6.1). Only safetensors'
numpy API is needed here, not torch."""

from __future__ import annotations

import json
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from aloha_jax import policies
from aloha_jax.policies import lerobot
from aloha_jax.policies.act.model import _Net
from tests.lerobot_fixtures import backbone_weights

DATA = os.path.join(os.path.dirname(__file__), "data", "lerobot")


def _pretrained(name: str, tmp_path) -> str:
    """The fixture's pretrained_model folder with its backbone weights drawn again in place."""
    src = os.path.join(DATA, name, "pretrained_model")
    dst = os.path.join(tmp_path, "pretrained_model")
    shutil.copytree(src, dst)
    with open(os.path.join(DATA, name, "backbone_shapes.json")) as f:
        shapes = {k: tuple(v) for k, v in json.load(f).items()}
    weights = {**load_file(os.path.join(src, "model.safetensors")), **backbone_weights(shapes)}
    save_file(weights, os.path.join(dst, "model.safetensors"))
    return dst


@pytest.fixture(scope="module")
def act(tmp_path_factory):
    folder = _pretrained("act", tmp_path_factory.mktemp("act"))
    config, params, norm = lerobot.read_act(folder)
    policy = policies.make(config, norm, 3)
    return policy, params, load_file(os.path.join(DATA, "act", "io.safetensors"))


def test_act_import_fills_exactly_our_tree(act):
    policy, params, io = act
    obs = {"agent_pos": jnp.zeros((1, 1, 4)), "pixels.top": jnp.zeros((1, 1, 64, 96, 3), jnp.uint8)}
    batch = {"obs": obs, "action": jnp.zeros((1, 5, 3)), "action_is_pad": jnp.zeros((1, 5), bool)}
    ours = jax.eval_shape(policy.init, jax.random.PRNGKey(0), batch)
    assert jax.tree.structure(ours) == jax.tree.structure(params)
    assert jax.tree.map(lambda a, b: a.shape == b.shape, ours, params) == jax.tree.map(lambda _: True, ours)


def test_act_actions_are_lerobots(act):
    """z = 0, uint8 camera and state in, actions in env units out: LeRobot's to 1e-5 (fp32, CPU)."""
    policy, params, io = act
    sample = jax.jit(lambda p, o: policy.sample_chunk(p, o, jax.random.PRNGKey(0), 1)[0])
    for i in range(len(io["state"])):
        obs = {"agent_pos": jnp.asarray(io["state"][i:i + 1]), "pixels.top": jnp.asarray(io["image"][i:i + 1])}
        chunk = sample(params, obs)
        np.testing.assert_allclose(chunk, io["actions"][i], atol=1e-5, rtol=0)


def test_act_posterior_is_lerobots(act):
    """The CVAE encoder on recorded action chunks (one padded after step 3): LeRobot's mu and
    log-variance."""
    policy, params, io = act
    state = policy.normalizer.normalize("obs/agent_pos", jnp.asarray(io["state"]))
    chunk = policy.normalizer.normalize("action", jnp.asarray(io["chunk"]))
    mu, logvar = policy.net.apply(params, state, chunk, jnp.asarray(io["chunk_is_pad"]), False, method=_Net.posterior)
    np.testing.assert_allclose(mu, io["mu"], atol=1e-5, rtol=0)
    np.testing.assert_allclose(logvar, io["logvar"], atol=1e-5, rtol=0)


def test_act_options_we_lack_are_refused(tmp_path):
    folder = os.path.join(DATA, "act", "pretrained_model")
    with open(os.path.join(folder, "config.json")) as f:
        config = json.load(f)
    for key, value, message in (("pre_norm", True, "LeRobot ACT option pre_norm=True is not supported"),
                                ("vision_backbone", "resnet34", "option vision_backbone='resnet34' is not supported"),
                                ("feedforward_activation", "gelu", "feedforward_activation='gelu' is not supported")):
        with pytest.raises(ValueError, match=message):
            lerobot.act_config({**config, key: value})
    env = {**config, "input_features": {**config["input_features"],
                                        "observation.environment_state": {"type": "ENV", "shape": [8]}}}
    with pytest.raises(ValueError, match="our ACT takes observation.state and cameras only"):
        lerobot.act_config(env)
    with pytest.raises(ValueError, match="no config.json"):
        lerobot.read_folder(str(tmp_path))


def test_import_writes_a_run_that_loads_the_same_weights(act, tmp_path):
    """experiments.import_policy's run folder (its config, common.imported, and runs.write_run) loads back
    through runs.load with the imported parameters, leaf for leaf; the env check refuses an env
    whose observation is not the policy's, in one line."""
    from aloha_jax import runs
    from experiments.configs import common

    policy, params, _ = act
    with open(os.path.join(DATA, "act", "pretrained_model", "config.json")) as f:
        lr = json.load(f)
    config = common.imported(lr, policy.config, "aloha_transfer_cube", "")
    assert config.env_config == "cameras=('top',);image_size=(64,96)" and config.eval.decoder == "open_loop"
    with pytest.raises(ValueError, match=r"--env=aloha_transfer_cube: observation agent_pos is 14, "
                                         r"the policy's observation.state is 4"):
        lerobot.check_env(runs.make_env(config), lr, f"--env={config.env}")
    out = os.path.join(tmp_path, "run")
    runs.write_run(out, config, policy.normalizer, params, imported_from={"lerobot": "fixture"})
    loaded_config, _, loaded, loaded_params, step = runs.load(out)
    assert step == 0 and loaded_config.policy.position_2d == "sine_normalized"
    assert jax.tree.all(jax.tree.map(lambda a, b: bool(np.array_equal(a, b)), params, loaded_params))
    assert loaded.normalizer.to_arrays().keys() == policy.normalizer.to_arrays().keys()
    with pytest.raises(ValueError, match="exists; choose a new folder"):
        runs.write_run(out, config, policy.normalizer, params)
