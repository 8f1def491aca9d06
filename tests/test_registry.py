import jax
import jax.numpy as jnp
import pytest

import envs
from envs.base import State


def test_all_envs_lists_every_registered_task_once():
    assert envs.ALL_ENVS == ["pusht", "aloha_transfer_cube", "aloha_insertion", "aloha_transport_place",
                             "aloha_flip_handover"]
    assert envs.ALL_ENVS == list(envs._REGISTRY)


def test_unknown_env_name_lists_valid_names():
    with pytest.raises(ValueError, match=r"unknown environment 'nope'.*valid names: \[.*'pusht'"):
        envs.load("nope")


def test_unknown_override_key_lists_valid_keys():
    with pytest.raises(ValueError, match=r"unknown config key\(s\) \['colour'\].*valid keys: \[.*'obs_type'"):
        envs.load("pusht", colour="red")


def test_unknown_obs_type_lists_valid():
    with pytest.raises(ValueError, match=r"unknown obs_type 'rgb'.*'pixels_agent_pos'"):
        envs.load("pusht", obs_type="rgb")


def test_register_rejects_duplicates_and_loads_new(pusht):
    with pytest.raises(ValueError, match="already registered"):
        envs.register("pusht", envs.pusht.PushT)
    envs.register("pusht_copy_for_test", envs.pusht.PushT)
    try:
        env = envs.load("pusht_copy_for_test", n_substeps=5)
        assert env.n_substeps == 5 and abs(env.dt - 0.05) < 1e-9
    finally:
        envs._REGISTRY.pop("pusht_copy_for_test")
        envs.ALL_ENVS.remove("pusht_copy_for_test")


def test_overrides_do_not_leak_into_defaults():
    envs.load("pusht", success_threshold=0.5)
    assert envs.get_default_config("pusht").success_threshold == 0.95


def test_wrong_action_shape_is_rejected(pusht):
    env, reset, _ = pusht
    state = reset(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"action must have shape \(2,\).*got \(3,\)"):
        env.step(state, jnp.zeros(3))


def test_wrong_reset_state_shape_is_rejected(pusht):
    env, _, _ = pusht
    with pytest.raises(ValueError, match=r"of shape \(5,\), got shape \(4,\)"):
        env.reset_to(jax.random.PRNGKey(0), jnp.zeros(4))


def test_state_is_a_pytree_with_contract_fields(pusht):
    _, reset, _ = pusht
    state = reset(jax.random.PRNGKey(0))
    assert isinstance(state, State)
    assert set(state.metrics) >= {"success", "coverage", "nan"}
    assert state.pipeline_state is state.data
    leaves = jax.tree.leaves(state)
    assert leaves and all(hasattr(x, "shape") for x in leaves)
