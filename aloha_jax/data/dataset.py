"""Training windows over stored demonstrations, and a seeded, jittable batch sampler on device.

One training sample per stored step t of an episode [s, e) (the reference implementations'
`SequenceSampler` with pad_before = obs_horizon - 1, pad_after = horizon - obs_horizon):
    obs      steps t - obs_horizon + 1 .. t            (edge-padded with step s before the start)
    action   steps t - obs_horizon + 1 .. + horizon - 1 (edge-padded with step e - 1 after the end)
    action_is_pad  True where the action step lies beyond the episode's end (ACT masks its
                   loss there; Diffusion Policy trains on the edge padding)
ACT is obs_horizon 1 (actions t .. t + chunk - 1); Diffusion Policy obs_horizon 2, horizon 16.

The sampler draws batch `step` from a permutation keyed by (seed, epoch), so batch k is a pure
function of (seed, k): a resumed run sees exactly the data an uninterrupted one would.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from aloha_jax.data import chunk_labels as labels_mod
from aloha_jax.data import demos, normalize


def window_indices(episode_ends: np.ndarray, obs_horizon: int, horizon: int):
    """Index arrays of every training window.

    Returns obs_idx [N, obs_horizon] int32, act_idx [N, horizon] int32, act_pad [N, horizon] bool
    (N = total steps), indices into the step arrays.
    """
    if obs_horizon < 1 or horizon < obs_horizon:
        raise ValueError(f"need 1 <= obs_horizon <= horizon, got obs_horizon={obs_horizon}, horizon={horizon}")
    ends = np.asarray(episode_ends, np.int64)
    starts = np.concatenate([[0], ends[:-1]])
    lengths = ends - starts
    t = np.arange(ends[-1])
    s = np.repeat(starts, lengths)[:, None]
    e = np.repeat(ends, lengths)[:, None]
    first = t[:, None] - obs_horizon + 1
    obs_raw = first + np.arange(obs_horizon)[None]
    act_raw = first + np.arange(horizon)[None]
    obs_idx = np.clip(obs_raw, s, e - 1)
    act_idx = np.clip(act_raw, s, e - 1)
    return obs_idx.astype(np.int32), act_idx.astype(np.int32), act_raw > e - 1


def obs_arrays(arrays: dict[str, np.ndarray]):
    """The observation of a loaded dataset: the array `obs`, or a dict {key: obs.<key>}."""
    if "obs" in arrays:
        return arrays["obs"]
    return {k[4:]: v for k, v in arrays.items() if k.startswith("obs.")}


@struct.dataclass
class Dataset:
    """Stored steps on device plus their window indices: a pytree, passed to jitted functions as
    an argument (closing over it would bake the whole dataset into the program as constants).

    obs: array [N, ...] or dict of arrays; action [N, A]; phase [N] (zeros when not recorded);
    chunk_label [N] (class index into the chunk sizes, `aloha_jax.data.chunk_labels`; zeros
    unless asked for); obs_idx [M, obs_horizon], act_idx / act_pad [M, horizon] (M = N windows).
    """

    obs: Any
    action: jax.Array
    phase: jax.Array
    obs_idx: jax.Array
    act_idx: jax.Array
    act_pad: jax.Array
    chunk_label: jax.Array

    @property
    def num_windows(self) -> int:
        return int(self.obs_idx.shape[0])

    @property
    def action_size(self) -> int:
        return int(self.action.shape[-1])

    def gather(self, idx: jax.Array) -> dict:
        """Windows `idx` [B] -> batch {"obs": [B, obs_horizon, ...], "action": [B, horizon, A],
        "action_is_pad": [B, horizon], "phase": [B, horizon], "chunk_label": [B] (the current
        step's)} (raw units; policies normalise)."""
        oi, ai = self.obs_idx[idx], self.act_idx[idx]
        return {
            "obs": jax.tree.map(lambda a: a[oi], self.obs),
            "action": self.action[ai],
            "action_is_pad": self.act_pad[idx],
            "phase": self.phase[ai],
            "chunk_label": self.chunk_label[oi[:, -1]],
        }


def load(workdir: str, obs_horizon: int, horizon: int, norm_mode: str = "minmax",
         max_episodes: int = 0, chunk_labels=None) -> tuple[Dataset, normalize.Normalizer, np.ndarray]:
    """Reads DIR/demos.npz (nothing is written there) -> (training windows of its first
    `max_episodes` episodes (all if 0), the normalisation statistics fitted to them, their
    episode seeds [E] uint32); bad files raise ValueError naming the problem. `chunk_labels`: a
    `chunk_labels.default_config()` to attach chunk-size labels (computed in memory over the whole
    dataset, then cut like the rest)."""
    arrays = demos.load(workdir)
    if chunk_labels is not None:
        arrays["chunk_label"] = labels_mod.compute(arrays, chunk_labels, demos.load_meta(workdir).get("phase_names", ()))
    arrays = demos.first_episodes(arrays, max_episodes)  # a prefix of the episodes (data-size studies)
    ends = arrays["episode_ends"]
    if arrays["action"].ndim != 2:
        raise ValueError(f"dataset {workdir}: 'action' must be [steps, action_size], got shape {arrays['action'].shape}")
    norm = normalize.fit(obs_arrays(arrays), arrays["action"], norm_mode)
    data = from_arrays(obs_arrays(arrays), arrays["action"], ends, obs_horizon, horizon,
                       arrays.get("phase"), arrays.get("chunk_label"))
    return data, norm, arrays["episode_seed"][:len(ends)]


def from_arrays(obs, action, episode_ends, obs_horizon: int, horizon: int, phase=None,
                chunk_label=None) -> Dataset:
    """A Dataset of per-step host arrays (obs [N, ...] or dict, action [N, A], optional phase /
    chunk_label [N]) with episodes ending at `episode_ends` [E]."""
    n = len(action)
    obs_idx, act_idx, act_pad = window_indices(episode_ends, obs_horizon, horizon)
    ints = lambda a: jnp.asarray(np.zeros(n, np.int32) if a is None else a, jnp.int32)
    return Dataset(
        obs=jax.tree.map(jnp.asarray, obs), action=jnp.asarray(action, jnp.float32),
        phase=ints(phase), obs_idx=jnp.asarray(obs_idx), act_idx=jnp.asarray(act_idx),
        act_pad=jnp.asarray(act_pad), chunk_label=ints(chunk_label))


def check_compatible(dataset: Dataset, env) -> None:
    """Raises ValueError (one line) when the dataset's observations or actions do not fit `env`."""
    want = normalize.flatten_obs(env.observation_size)
    have = jax.tree.map(lambda a: tuple(a.shape[1:]), dataset.obs)
    if isinstance(want, dict) != isinstance(have, dict) or (
            not isinstance(want, dict) and (tuple(np.atleast_1d(want)) != have)) or (
            isinstance(want, dict) and {k: tuple(np.atleast_1d(v)) for k, v in want.items()} != have):
        raise ValueError(f"dataset observations have shape {have}, the env's are {want}")
    if dataset.action_size != env.action_size:
        raise ValueError(f"dataset actions have size {dataset.action_size}, the env's {env.action_size}")


class Sampler:
    """A jittable `sampler(dataset, step, perms=None) -> batch dict`: epoch = step // per_epoch
    picks a permutation keyed by (seed, epoch); the last partial batch of each epoch is dropped.
    A permutation of every window is the costly part (a sort; ~0.1 s for 150k windows on a CPU),
    so a loop of n steps computes `epoch_perms(first_step, n)` once and passes it to every step."""

    def __init__(self, num_windows: int, batch_size: int, seed: int):
        if batch_size > num_windows:
            raise ValueError(f"batch_size {batch_size} exceeds the dataset's {num_windows} training windows")
        self.m, self.batch_size = num_windows, batch_size
        self.per_epoch = num_windows // batch_size
        self.key = jax.random.PRNGKey(seed)

    def perm(self, epoch) -> jax.Array:
        """[m] window order of `epoch`."""
        return jax.random.permutation(jax.random.fold_in(self.key, epoch), self.m)

    def epoch_perms(self, first_step, steps: int) -> tuple[jax.Array, jax.Array]:
        """Steps first_step .. first_step + steps - 1 -> (their first epoch, the orders of every
        epoch they touch [n, m])."""
        first = first_step // self.per_epoch
        n = (steps - 1) // self.per_epoch + 2
        return first, jax.vmap(self.perm)(first + jnp.arange(n))

    def __call__(self, dataset: Dataset, step, perms=None) -> dict:
        epoch, i = step // self.per_epoch, step % self.per_epoch
        perm = self.perm(epoch) if perms is None else perms[1][epoch - perms[0]]
        idx = jax.lax.dynamic_slice_in_dim(perm, i * self.batch_size, self.batch_size)
        return dataset.gather(idx)


def make_sampler(dataset: Dataset, batch_size: int, seed: int) -> Sampler:
    """The dataset's `Sampler` of `batch_size` windows a step."""
    return Sampler(dataset.num_windows, batch_size, seed)
