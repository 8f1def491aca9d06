"""VQ-BeT (Lee et al. 2024) in Flax, as LeRobot releases it for Push-T: the settings (`config`),
the residual quantiser (`rvq`), the VQ-VAE over action chunks (`vqvae`), the causal GPT with the
focal loss and code sampling (`gpt`), and the policy (`model`: tokens, heads, the two training
stages, sampling at a temperature)."""

from aloha_jax.policies.vqbet import config, gpt, rvq, vqvae
from aloha_jax.policies.vqbet.config import default_config, validate
from aloha_jax.policies.vqbet.model import VQBeTPolicy

__all__ = ["VQBeTPolicy", "config", "default_config", "gpt", "rvq", "validate", "vqvae"]
