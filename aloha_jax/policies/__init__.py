"""Policies behind one interface (`aloha_jax.policies.base.Policy`), one folder each with its
config beside its model; `make(config, normalizer, action_size)` builds the one `config.name`
names.

    act/        ACT: CVAE + transformer over joints (+ cameras), chunks of k actions
    diffusion/  Diffusion Policy: a conditional 1-D U-Net, DDPM / DDIM sampling
    adaptive/   adaptive action chunking: shared encoder, action head, chunk-size head
    vqbet/      VQ-BeT: a residual VQ-VAE over action chunks, a causal GPT predicting codes + offsets
    nets/       networks they share (ResNet-18, transformer layers, U-Net, ViT, chunk-size head)
"""

from __future__ import annotations

import ml_collections

from aloha_jax.policies import act, adaptive, diffusion, vqbet
from aloha_jax.policies.base import Policy

_POLICIES = {"act": (act.ACTPolicy, act.default_config), "adaptive": (adaptive.AdaptivePolicy, adaptive.default_config),
             "diffusion": (diffusion.DiffusionPolicy, diffusion.default_config),
             "vqbet": (vqbet.VQBeTPolicy, vqbet.default_config)}
NAMES = tuple(sorted(_POLICIES))


def default_config(name: str) -> ml_collections.ConfigDict:
    if name not in _POLICIES:
        raise ValueError(f"unknown policy {name!r}; valid: {list(NAMES)}")
    return _POLICIES[name][1]()


def make(config: ml_collections.ConfigDict, normalizer, action_size: int) -> Policy:
    """config: a policy config (`default_config(name)` with overrides); unknown keys raise."""
    name = config.get("name")
    defaults = default_config(name)
    unknown = sorted(set(config.keys()) - set(defaults.keys()))
    if unknown:
        raise ValueError(f"unknown {name} policy config key(s) {unknown}; valid: {sorted(defaults.keys())}")
    merged = ml_collections.ConfigDict(defaults.to_dict())
    merged.update(config.to_dict())
    return _POLICIES[name][0](merged, normalizer, action_size)


def size(config: dict) -> dict:
    """A policy config's size by name, as results record it: {"unet": "released" | "small" |
    "<widths>"} for a diffusion policy, {} for the others (their configs hold their sizes)."""
    return {"unet": diffusion.unet_size(config["down_dims"])} if config.get("name") == "diffusion" else {}


__all__ = ["NAMES", "Policy", "default_config", "make", "size"]
