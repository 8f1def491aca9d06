"""Decoding strategies: how sampled action chunks become one action per control step.

Every decoder is a pure, vmappable state machine (one episode; the rollout vmaps it):

    dec_state = decoder.init(action_size, chunk_size)
    dec_state = decoder.plan(dec_state, sample_fn, rng, weak_fn)   # when decoder.needs_plan(dec_state, t)
    action, dec_state = decoder.act(dec_state)                     # every step

`sample_fn(rng, n, **kw) -> [n, chunk_size, A]` draws n chunks from the policy for the episode's
current observation history (`kw`: the diffusion sampler's `init_noise`, `noise_scale`);
`weak_fn` the same for BID's weak policy. Splitting planning from acting lets the rollout call
the (costly) sampler only on the steps where the decoder needs it: the choice is a `lax.cond` on
whether any episode plans (for fixed-rate decoders every episode agrees), rather than a
per-episode select that would run the sampler every step anyway. `decoder.traced()` names state
entries the rollout takes as traced arguments, so that decoders differing only in them (open
loop at any action horizon) share one compiled rollout.
"""

from __future__ import annotations

import re

from aloha_jax import overrides
from aloha_jax.decoding.base import Decoder, Gate, OpenLoop
from aloha_jax.decoding.strategies import BID, EMA, Sampled, TemporalEnsemble, shift

NAMES = ("open_loop", "closed_loop", "temporal_ensemble", "ema", "warmstart", "lowvar", "bid", "adaptive", "frozen")
DIFFUSION_ONLY = ("warmstart", "lowvar")


def make(name: str, policy, defaults: dict | None = None, **kw) -> Decoder:
    """A decoder by name, with the reference defaults (closed loop for the resampling decoders;
    BID: N 15, num_mode 3, rho 0.5; EMA beta 0.5; low-variance noise scale 0.5; temporal
    ensembling m 0.01; adaptive: the policy's K_t; frozen: K = 25, open loop); keyword arguments override
    them. `name@K` sets the action horizon (`open_loop@10`: execute 10 actions per chunk),
    `frozenK` the frozen gate's K (`frozen25`, the same as `frozen@25`), and `:key=value` suffixes any other argument
    (`temporal_ensemble:noise_scale=0`, `bid:rho=0.9:num_samples=8`), so that a sweep's decoder
    list can name them. `defaults` replaces reference defaults of whichever decoder takes those
    keys (the sweep's `--bid_samples`), below `kw` and the suffixes; keys the decoder does not
    take are ignored there. Unknown names or arguments raise."""
    name, _, suffix = name.partition(":")
    m = re.fullmatch(r"([a-z_]+?)(?:@(\d+)|(?<=frozen)(\d+))?", name)
    if m is None or m.group(1) not in NAMES:
        raise ValueError(f"unknown decoder {name!r}; valid: {list(NAMES)} (open_loop@K, frozenK)")
    name, horizon, frozen_k = m.groups()
    horizon = horizon if frozen_k is None else frozen_k  # frozenK: K actions open loop (below)
    if horizon is not None:
        if "action_horizon" in kw:
            raise ValueError(f"decoder {name}@{horizon}: the action horizon is given twice")
        kw = {**kw, "action_horizon": int(horizon)}

    def take(**reference):
        base = {**reference, **{k: v for k, v in (defaults or {}).items() if k in reference}}
        unknown = sorted(set(kw) - set(base))
        if unknown:
            raise ValueError(f"unknown argument(s) {unknown} for decoder {name!r}; valid: {sorted(base)}")
        # `:key=value` suffixes, cast to the type of the default they replace
        keys = [pair.partition("=")[0] for pair in suffix.split(":") if suffix]
        if len(set(keys)) < len(keys):
            raise ValueError(f"decoder {name!r}: suffix {suffix!r} names a key twice; give each key once")
        given = overrides.parse(base, suffix.replace(":", ";"), f"decoder {name!r}")
        if set(given) & set(kw):
            raise ValueError(f"decoder {name!r}: argument(s) {sorted(set(given) & set(kw))} given twice")
        args = {**base, **kw, **given}
        # warm starts and scaled initial noise act on a diffusion sampler's noise (ACT's prior
        # draws have no such knob): one rule for the decoders built on them and any noise_scale
        if (name in DIFFUSION_ONLY or args.get("noise_scale", 1.0) != 1.0) and not hasattr(policy, "init_noise_from"):
            what = f"decoder {name!r}" if name in DIFFUSION_ONLY else f"{name} noise_scale"
            raise ValueError(f"{what} needs a diffusion policy; got {type(policy).__name__}")
        return args

    if name == "open_loop":
        return OpenLoop(**take(action_horizon=policy.action_horizon))
    if name == "closed_loop":
        return OpenLoop(**take(action_horizon=1))
    if name == "temporal_ensemble":
        return TemporalEnsemble(**take(m=0.01, noise_scale=1.0))
    if name == "ema":
        return EMA(**take(beta=0.5, action_horizon=1))
    if name == "warmstart":
        return Sampled(**take(action_horizon=1, noise_scale=1.0), warmstart=True, to_init=policy.init_noise_from)
    if name == "lowvar":
        return Sampled(**take(action_horizon=1, noise_scale=0.5))
    if name == "bid":
        return BID(**take(num_samples=15, num_mode=3, rho=0.5, action_horizon=1))
    if name == "frozen":
        # the paper's Ours-Frozen: the gate with K fixed, i.e. K actions of each chunk open loop
        # and then a replan; as OpenLoop it shares the fixed-chunk rows' compiled rollout
        return OpenLoop(**take(action_horizon=25))
    if name == "adaptive":
        if not getattr(policy, "sizes", ()):
            raise ValueError(f"decoder 'adaptive' needs a policy with a chunk-size head (adaptive, or ACT with "
                             f"chunk_sizes); got {type(policy).__name__}")
        return Gate(**take())
    raise ValueError(f"unknown decoder {name!r}; valid: {list(NAMES)}")


__all__ = ["BID", "Decoder", "EMA", "Gate", "NAMES", "OpenLoop", "Sampled", "TemporalEnsemble", "make", "shift"]
