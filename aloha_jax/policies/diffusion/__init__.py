"""Diffusion Policy (Chi et al. 2023): `config.py`, `model.py` (DiffusionPolicy), `schedule.py` (DDPM / DDIM)."""

from aloha_jax.policies.diffusion.config import default_config, unet_size, validate
from aloha_jax.policies.diffusion.model import DiffusionPolicy

__all__ = ["DiffusionPolicy", "default_config", "unet_size", "validate"]
