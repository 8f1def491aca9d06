"""The one "key=value;..." parser behind env configs (--env_config) and label_chunks --overrides."""

import pytest

from aloha_jax.utils import overrides
from experiments import cli
from aloha_jax.data import chunk_labels


def test_values_take_the_type_of_their_default():
    defaults = {"n": 10, "dt": 0.002, "flag": False, "name": "a", "dims": (6, 13)}
    got = overrides.parse(defaults, "n=5; dt=0.004, flag=true;name=b;dims=(1, 2)", "test")
    assert got == {"n": 5, "dt": 0.004, "flag": True, "name": "b", "dims": (1, 2)}
    assert type(got["n"]) is int and type(got["dims"]) is tuple
    assert overrides.parse(defaults, "dims=7", "test") == {"dims": (7,)}
    assert overrides.parse(defaults, "", "test") == {}


@pytest.mark.parametrize("text, msg", [
    ("colour=red", r"unknown config key 'colour' for test; valid keys: \['dims', 'n'\]"),
    ("n", "expected key=value"),
    ("n=five", r"bad value 'five' for test config key 'n' \(int\)"),
    ("dims=(1,", "bad value"),
])
def test_bad_overrides_name_what_is_wrong(text, msg):
    with pytest.raises(ValueError, match=msg):
        overrides.parse({"n": 1, "dims": (1, 2)}, text, "test")


def test_env_configs_and_the_label_heuristic_share_it():
    assert cli.env_overrides("aloha_transfer_cube", "n_substeps=5;timestep=0.004") == {"n_substeps": 5, "timestep": 0.004}
    with pytest.raises(ValueError, match="unknown config key 'substeps' for pusht"):
        cli.env_overrides("pusht", "substeps=5")
    config = chunk_labels.default_config("aloha_transport_place")
    got = overrides.parse(config, "gripper_window=3;gripper_dims=(6,)", "the chunk-label heuristic")
    assert got == {"gripper_window": 3, "gripper_dims": (6,)}
