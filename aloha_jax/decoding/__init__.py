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

from aloha_jax.decoding.base import ChunkDecoder, Decoder, Gate, OpenLoop, PairedWeak, StageSchedule
from aloha_jax.decoding.strategies import BID, EMA, Sampled, TemporalEnsemble, shift
from aloha_jax.utils import overrides

DIFFUSION_ONLY = ("warmstart", "lowvar")


# BID's reference settings
_BID = {"num_samples": 15, "num_mode": 3, "rho": 0.5, "action_horizon": 1}

# name -> policy -> (decoder class, reference defaults (overridable), fixed arguments)
_REFERENCE = {
    "open_loop": lambda p: (OpenLoop, {"action_horizon": p.action_horizon}, {}),
    "closed_loop": lambda p: (OpenLoop, {"action_horizon": 1}, {}),
    "temporal_ensemble": lambda p: (TemporalEnsemble, {"m": 0.01, "noise_scale": 1.0}, {}),
    "ema": lambda p: (EMA, {"beta": 0.5, "action_horizon": 1}, {}),
    "warmstart": lambda p: (Sampled, {"action_horizon": 1, "noise_scale": 1.0},
                            {"warmstart": True, "to_init": p.init_noise_from if p.fixed_noise else None}),
    "lowvar": lambda p: (Sampled, {"action_horizon": 1, "noise_scale": 0.5}, {}),
    "bid": lambda p: (BID, _BID, {}),
    # the reference code's selection exactly, its negative-term indexing included (see BID)
    "bid_released": lambda p: (BID, _BID, {"released": True}),
    # VQ-BeT's reference (bid_lerobot's bidirectional_sampler): 20 + 20 samples, beta 0.9, the
    # 10 most coherent survive, scored by forward contrast alone
    "bid_lerobot": lambda p: (BID, {**_BID, "num_samples": 20, "num_mode": 2, "rho": 0.9},
                              {"released": True, "score_back": False, "pos_counts_self": True}),
    # the paper's Ours-Frozen: the gate with K fixed, i.e. K actions of each chunk open loop and
    # then a replan; as OpenLoop it shares the fixed-chunk rows' compiled rollout
    "frozen": lambda p: (OpenLoop, {"action_horizon": 25}, {}),
    "adaptive": lambda p: (Gate, {}, {}),
    # the gate with K_t read from the task's stage (an upper bound on a gate over those lengths)
    "stage_schedule": lambda p: (StageSchedule, {"lengths": ()}, {}),
}
# decoders whose main argument may be given bare: stage_schedule:30-30-5-5 is lengths=(30,30,5,5)
# ('-' since ',' separates the entries of a --decoders list; ',' is taken too)
_BARE = {"stage_schedule": "lengths"}
NAMES = tuple(_REFERENCE)


def parse_name(name: str) -> tuple[str, int | None, str]:
    """'open_loop@10', 'frozen25', 'bid:rho=0.9' -> (base name, action horizon or None, suffix)."""
    name, _, suffix = name.partition(":")
    m = re.fullmatch(r"([a-z_]+?)(?:@(\d+)|(?<=frozen)(\d+))?", name)
    if m is None or m.group(1) not in NAMES:
        raise ValueError(f"unknown decoder {name!r}; valid: {list(NAMES)} (open_loop@K, frozenK)")
    base, horizon, frozen_k = m.groups()
    horizon = horizon if frozen_k is None else frozen_k  # frozenK: K actions open loop
    first, sep, rest = suffix.partition(":")
    if base in _BARE and first and "=" not in first:
        suffix = f"{_BARE[base]}=({first.replace('-', ',')},){sep}{rest}"
    return base, None if horizon is None else int(horizon), suffix


def _arguments(name: str, reference: dict, defaults: dict | None, kw: dict, suffix: str) -> dict:
    """The reference defaults, replaced by `defaults` (keys the decoder takes), `kw` and the
    `:key=value` suffixes (each cast to the type of the default it replaces), in that order."""
    base = {**reference, **{k: v for k, v in (defaults or {}).items() if k in reference}}
    unknown = sorted(set(kw) - set(base))
    if unknown:
        raise ValueError(f"unknown argument(s) {unknown} for decoder {name!r}; valid: {sorted(base)}")
    keys = [pair.partition("=")[0] for pair in suffix.split(":") if suffix]
    if len(set(keys)) < len(keys):
        raise ValueError(f"decoder {name!r}: suffix {suffix!r} names a key twice; give each key once")
    given = overrides.parse(base, suffix.replace(":", ";"), f"decoder {name!r}")
    if set(given) & set(kw):
        raise ValueError(f"decoder {name!r}: argument(s) {sorted(set(given) & set(kw))} given twice")
    return {**base, **kw, **given}


def make(name: str, policy, defaults: dict | None = None, **kw) -> Decoder:
    """A decoder by name, with the reference defaults (closed loop for the resampling decoders;
    BID: N 15, num_mode 3, rho 0.5 (`bid_released`: the same with the reference code's
    selection; `bid_lerobot`: VQ-BeT's reference, N 20, num_mode 2, rho 0.9); EMA beta 0.5;
    low-variance noise scale 0.5; temporal ensembling m 0.01; adaptive: the policy's K_t; frozen:
    K = 25, open loop; stage_schedule: the chunk lengths per stage, `stage_schedule:30-30-5-5`);
    keyword arguments override them. `name@K` sets the action horizon (`open_loop@10`: execute 10 actions per chunk),
    `frozenK` the frozen gate's K (`frozen25`, the same as `frozen@25`), and `:key=value` suffixes any other argument
    (`temporal_ensemble:noise_scale=0`, `bid:rho=0.9:num_samples=8`), so that a sweep's decoder
    list can name them. `defaults` replaces reference defaults of whichever decoder takes those
    keys (the sweep's `--config.bid_samples`), below `kw` and the suffixes; keys the decoder does not
    take are ignored there. Unknown names or arguments raise."""
    base, horizon, suffix = parse_name(name)
    if horizon is not None:
        if "action_horizon" in kw:
            raise ValueError(f"decoder {base}@{horizon}: the action horizon is given twice")
        kw = {**kw, "action_horizon": horizon}
    if base == "adaptive" and not policy.sizes:
        raise ValueError(f"decoder {base!r} needs a policy with a chunk-size head (adaptive, or ACT with "
                         f"chunk_sizes); got {type(policy).__name__}")
    cls, reference, fixed = _REFERENCE[base](policy)
    if issubclass(cls, ChunkDecoder):  # chunks carry the prediction's past steps (see ChunkDecoder)
        fixed = {**fixed, "past": policy.past_steps}
    args = _arguments(base, reference, defaults, kw, suffix)
    # warm starts and scaled initial noise act on a diffusion sampler's noise (ACT's prior
    # draws have no such knob): one rule for the decoders built on them and any noise_scale
    if (base in DIFFUSION_ONLY or args.get("noise_scale", 1.0) != 1.0) and not policy.fixed_noise:
        what = f"decoder {base!r}" if base in DIFFUSION_ONLY else f"{base} noise_scale"
        raise ValueError(f"{what} needs a diffusion policy; got {type(policy).__name__}")
    if issubclass(cls, BID) and not policy.stochastic:
        raise ValueError(f"decoder {base!r} picks among sampled candidates; {type(policy).__name__} gives one "
                         "prediction per observation")
    return cls(**args, **fixed)


__all__ = ["BID", "Decoder", "EMA", "Gate", "NAMES", "OpenLoop", "PairedWeak", "Sampled", "StageSchedule",
           "TemporalEnsemble", "make", "parse_name", "shift"]
