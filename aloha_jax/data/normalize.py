"""Per-key normalisation of observations and actions, stored as plain arrays beside the data.

Float arrays are mapped to [-1, 1] by their per-dimension min and max (Diffusion Policy's
`LinearNormalizer`, mode "limits") or standardised by mean and std ("meanstd", ACT's choice);
uint8 images always map [0, 255] to [-1, 1]. Dimensions that never change (range or std below
1e-4) are only shifted, so a constant input cannot blow up to inf. In "meanstd" a nearly constant
dimension's std is floored at `MIN_STD` (1e-2, as ACT's code clips it): a demo set in which the
carried bar stays level to 0.1 degrees would otherwise scale its tilt by ~500, and the few degrees
a policy's own rollout adds become inputs far outside anything it was trained on.

A `Normalizer` is a frozen object (not a pytree) holding numpy statistics: jitted code closes over
them as constants. Its statistics round-trip through a flat dict of arrays
(`to_arrays` / `from_arrays`) that `io.write_npz` stores without pickle.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import numpy as np

MODES = ("minmax", "meanstd")
_EPS = 1e-4
MIN_STD = 1e-2  # meanstd: ACT clips std to >= 1e-2


def flatten_obs(obs: Any) -> Any:
    """A nested dict observation as one flat dict, keys joined by "." (gym-aloha's
    {"pixels": {"top": ...}, "agent_pos": ...} -> {"pixels.top": ..., "agent_pos": ...}, the keys
    datasets store as obs.<key>); an array, or a flat dict, as it is."""
    if not isinstance(obs, Mapping):
        return obs
    flat = {}
    for key, value in obs.items():
        inner = {f"{key}.{k}": v for k, v in flatten_obs(value).items()} if isinstance(value, Mapping) else {key: value}
        clash = sorted(set(inner) & set(flat))
        if clash:
            raise ValueError(f"observation keys {clash} occur both nested and flat")
        flat.update(inner)
    return flat


@dataclasses.dataclass(frozen=True)
class Normalizer:
    """scale/offset per named array: normalized = x * scale + offset (broadcast over the last axis).

    `stats` maps a name ("action", "obs", or "obs/<key>" for dict observations, e.g.
    "obs/agent_pos", "obs/pixels.top") to
    {"scale": [D], "offset": [D]} float32 arrays (D = the array's trailing shape).
    """

    stats: Mapping[str, Mapping[str, np.ndarray]]

    def normalize(self, name: str, x: jax.Array) -> jax.Array:
        s = self._get(name)
        return x.astype(jnp.float32) * s["scale"] + s["offset"]

    def unnormalize(self, name: str, y: jax.Array) -> jax.Array:
        s = self._get(name)
        return (y - s["offset"]) / s["scale"]

    def normalize_obs(self, obs: Any) -> Any:
        """obs: an array or a (nested) dict of arrays (the env's observation structure, any
        leading axes) -> an array or a flat dict (`flatten_obs` keys)."""
        if isinstance(obs, Mapping):
            return {k: self.normalize(f"obs/{k}", v) for k, v in flatten_obs(obs).items()}
        return self.normalize("obs", obs)

    def _get(self, name):
        if name not in self.stats:
            raise ValueError(f"no normalisation statistics for {name!r}; have {sorted(self.stats)}")
        return self.stats[name]

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {f"{name}:{field}": np.asarray(v) for name, s in self.stats.items() for field, v in s.items()}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> "Normalizer":
        stats: dict[str, dict[str, np.ndarray]] = {}
        for key, value in arrays.items():
            if ":" not in key:
                raise ValueError(f"bad normalisation entry {key!r}: expected 'name:field'")
            name, field = key.rsplit(":", 1)
            stats.setdefault(name, {})[field] = np.asarray(value, np.float32)
        for name, s in stats.items():
            if set(s) != {"scale", "offset"}:
                raise ValueError(f"normalisation statistics for {name!r} need scale and offset, got {sorted(s)}")
        return cls(stats)


def is_image(x) -> bool:
    """uint8 leaves with a trailing [H, W, 3] are camera images."""
    return x.dtype == jnp.uint8 and x.ndim >= 3 and x.shape[-1] == 3


def _affine(x: np.ndarray, mode: str) -> dict[str, np.ndarray]:
    if x.dtype == np.uint8:  # images: fixed [0, 255] -> [-1, 1]
        shape = x.shape[-1:]
        return {"scale": np.full(shape, 2.0 / 255.0, np.float32), "offset": np.full(shape, -1.0, np.float32)}
    x = x.reshape(len(x), -1) if x.ndim == 1 else x.reshape(-1, x.shape[-1])
    x = x.astype(np.float64)
    if mode == "minmax":
        lo, hi = x.min(0), x.max(0)
        rng = hi - lo
        flat = rng < _EPS
        scale = np.where(flat, 1.0, 2.0 / np.where(flat, 1.0, rng))
        offset = np.where(flat, -(lo + hi) / 2, -1.0 - lo * scale)
    elif mode == "meanstd":
        mean, std = x.mean(0), x.std(0)
        std = np.where(std < _EPS, 1.0, np.maximum(std, MIN_STD))
        scale, offset = 1.0 / std, -mean / std
    else:
        raise ValueError(f"unknown normalisation mode {mode!r}; valid: {list(MODES)}")
    return {"scale": scale.astype(np.float32), "offset": offset.astype(np.float32)}


def fit(obs: Any, action: np.ndarray, mode: str = "minmax") -> Normalizer:
    """Statistics of a dataset's observations (array or dict of arrays [N, ...]) and actions [N, A]."""
    stats = {"action": _affine(np.asarray(action), mode)}
    if isinstance(obs, Mapping):
        for k, v in flatten_obs(obs).items():
            stats[f"obs/{k}"] = _affine(np.asarray(v), mode)
    else:
        stats["obs"] = _affine(np.asarray(obs), mode)
    return Normalizer(stats)
