"""Decoding strategies: how sampled action chunks become one action per control step.

Every decoder is a pure, vmappable state machine (one episode; the rollout vmaps it):

    dec_state = decoder.init(action_size, chunk_size)
    dec_state = decoder.plan(dec_state, sample_fn, rng)   # every `replan_every` steps
    action, dec_state = decoder.act(dec_state)            # every step

`sample_fn(rng, n) -> [n, chunk_size, A]` draws n chunks from the policy for the episode's
current observation history. Splitting planning from acting lets the rollout call the (costly)
sampler only on the steps where some decoder needs it: `replan_every` is static, so the choice
is a `lax.cond` on the shared time step rather than a per-episode select that would run the
sampler every step anyway.
"""

from __future__ import annotations

from aloha_jax.decoding.base import Decoder, OpenLoop, make

__all__ = ["Decoder", "OpenLoop", "make"]
