"""The adaptive-chunking policy (Wen et al. 2026): `config.py` and `model.py` (AdaptivePolicy)."""

from aloha_jax.policies.adaptive.config import default_config, validate
from aloha_jax.policies.adaptive.model import AdaptivePolicy

__all__ = ["AdaptivePolicy", "default_config", "validate"]
