"""ACT (Zhao et al. 2023): `config.py` (default_config, validate) and `model.py` (ACTPolicy)."""

from aloha_jax.policies.act.config import default_config, validate
from aloha_jax.policies.act.model import ACTPolicy

__all__ = ["ACTPolicy", "default_config", "validate"]
