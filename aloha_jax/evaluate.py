"""Evaluation: roll a policy out in the batched env through a decoder and summarise with 95%
intervals. Episodes are sharded over all local devices (episode axis); the compiled rollout is
reused for every batch."""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from aloha_jax import decoding, rollout
from aloha_jax.data.demos import episode_seeds


def train_seed_overlap(dataset_dir: str, seeds, episodes: int) -> int | None:
    """How many of the evaluation episodes (episode-seed sets `seeds`, `episodes` each) share an
    episode seed, and so the initial state, with an episode of the training demos in
    `dataset_dir` (`generate_demos --seed S` and an evaluation at seed S start from the same
    states). None when the dataset cannot be read here (e.g. a shipped policy without its demos)."""
    import os

    path = os.path.join(dataset_dir or "", "demos.npz")
    if not dataset_dir or not os.path.exists(path):
        return None
    with np.load(path, allow_pickle=False) as d:
        if "episode_seed" not in d.files:
            return None
        train = set(d["episode_seed"].tolist())
    return int(sum(len(train.intersection(episode_seeds(s, episodes).tolist())) for s in seeds))


def episode_keys(seed: int, episodes: int) -> jax.Array:
    """[episodes, 2] keys; episode i's key depends only on (seed, i)."""
    return jax.vmap(jax.random.PRNGKey)(jnp.asarray(episode_seeds(seed, episodes)))


def _same(a, b) -> bool:
    """Whether two decoders' static forms are equal (False where their fields do not compare)."""
    try:
        return type(a) is type(b) and bool(a == b)
    except Exception:  # e.g. a field holding arrays
        return False


class Evaluator:
    """One compiled rollout (env, policy, decoder, noise model, step count), reused for every
    batch, noise level and seed, and for every decoder with the same `static_form()` (open loop
    at any action horizon); episodes sharded over `devices` (default: all local ones)."""

    def __init__(self, env, policy, decoder, max_steps: int = 0, noise=None, weak_policy=None,
                 devices=None, batch_size: int = 1000, **perturb):
        """perturb: `init_perturbation` / `obs_noise` of `rollout.make_rollout`."""
        self.mesh = Mesh(np.asarray(devices if devices is not None else jax.devices()), ("batch",))
        self.batch_size = batch_size - batch_size % self.mesh.size
        if self.batch_size < 1:
            raise ValueError(f"need at least {self.mesh.size} episodes per batch (one per device)")
        self.steps = max_steps or int(env.config.episode_length)
        self.action_size, self.chunk_size = env.action_size, policy.chunk_size
        self.decoder = decoder
        self.check(decoder)
        self.run = jax.jit(rollout.make_rollout(env, policy, decoder.static_form(), self.steps, noise,
                                                weak_policy=weak_policy, **perturb))
        self.sharding = NamedSharding(self.mesh, P("batch"))
        self.replicated = NamedSharding(self.mesh, P())

    def serves(self, decoder) -> bool:
        """Whether this evaluator's compiled rollout can run `decoder` (same static form)."""
        return _same(decoder.static_form(), self.decoder.static_form())

    def check(self, decoder):
        """Raises ValueError where `decoder` does not fit the policy (e.g. an action horizon past
        its chunk); abstract, so nothing is computed."""
        jax.eval_shape(lambda: decoder.init(self.action_size, self.chunk_size))

    def episodes(self, params, keys: jax.Array, noise_level: float = 0.0, weak_params=None,
                 progress=None, init=None, decoder=None, robust=None) -> tuple[dict, float]:
        """keys [E, 2], init (optional) [E, init_state_size] initial object states, decoder
        (optional: one this evaluator `serves`; default the one it was built for), robust
        (optional: {model name: {field: magnitude}} of the robustness models it was built with,
        `rollout.make_rollout`'s traced `robust`) ->
        (per-episode result arrays [E] (numpy), wall seconds)."""
        decoder = self.decoder if decoder is None else decoder
        if decoder is not self.decoder:  # the one it was built for was checked then
            if not self.serves(decoder):
                raise ValueError(f"this evaluator's rollout was compiled for {self.decoder}, not {decoder}")
            self.check(decoder)
        dec_args = {k: jnp.asarray(v) for k, v in decoder.traced().items()} or None
        # (a model it was built without, or an unknown field: the rollout's trace says so in one line)
        robust = {m: {f: jnp.asarray(v, jnp.float32) for f, v in fs.items()} for m, fs in (robust or {}).items()}
        params = jax.device_put(params, self.replicated)
        if weak_params is not None:
            weak_params = jax.device_put(weak_params, self.replicated)
        level = jnp.asarray(noise_level, jnp.float32)
        e, b = keys.shape[0], min(self.batch_size, keys.shape[0] + (-keys.shape[0]) % self.mesh.size)
        parts, t0 = [], time.perf_counter()
        for start in range(0, e, b):
            k = keys[start:start + b]
            i = None if init is None else jnp.asarray(init[start:start + b], jnp.float32)
            n = k.shape[0]
            if n < b:  # the last batch: pad with repeats (same compiled shape), drop after
                k = jnp.concatenate([k, jnp.repeat(k[-1:], b - n, axis=0)])
                i = None if i is None else jnp.concatenate([i, jnp.repeat(i[-1:], b - n, axis=0)])
            i = None if i is None else jax.device_put(i, self.sharding)
            out = jax.device_get(self.run(params, jax.device_put(k, self.sharding), level, weak_params, i, dec_args,
                                         robust or None))
            parts.append({key: v[:n] for key, v in out.items()})
            if progress is not None:
                progress(start + n)
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}, time.perf_counter() - t0


def run_episodes(env, policy, params, decoder, episodes: int, batch_size: int, seed: int,
                 max_steps: int = 0, noise=None, noise_level: float = 0.0, devices=None,
                 progress=None, init=None) -> tuple[dict, float]:
    """init (optional): [episodes, init_state_size] initial object states.
    -> (per-episode result arrays [episodes] (numpy), wall seconds)."""
    ev = Evaluator(env, policy, decoder, max_steps, noise, devices=devices, batch_size=min(batch_size, episodes))
    return ev.episodes(params, episode_keys(seed, episodes), noise_level, progress=progress, init=init)


def evaluate(env, policy, params, decoder, episodes: int, batch_size: int, seed: int,
             max_steps: int = 0, **kwargs) -> dict:
    result, wall = run_episodes(env, policy, params, decoder, episodes, batch_size, seed, max_steps, **kwargs)
    summary = rollout.summarize(result)
    summary["wall_s"] = round(wall, 2)
    summary["episodes_per_s"] = round(episodes / wall, 2)
    return summary


def sweep(env, policy, params, decoders: dict, noise_levels, episodes: int, seeds: int, seed: int = 0,
          batch_size: int = 1000, max_steps: int = 0, weak_policy=None, weak_params=None, devices=None,
          log=print, on_cell=None, noise_model: str = "chunk", settings: dict | None = None) -> list[dict]:
    """Every decoder x robustness setting x noise level, `episodes` per seed for `seeds` seeds
    (episode seeds of seed `seed + s`, so the same episodes meet every decoder). decoders: {name:
    Decoder}. Action noise: `noise_model` ('chunk': envs.noise.ChunkNoise, the BID reference's;
    'step': ActionNoise) with the level traced. settings: {name: {"init_perturbation":
    InitPerturbation, "obs_noise": ObsNoise}} (default {"nominal": {}}), the robustness models of
    `rollout.make_rollout`; their magnitudes are traced too (a model a setting lacks runs at
    magnitude 0), so one compile per decoder static form serves every setting and level.
    `on_cell(cells)` is called after each finished cell (e.g. to save partial results).
    -> cells [{"decoder", "setting", "noise", "episodes", "success_rate", "success_ci95",
    "mean_max_reward", "seed_success_rates", ..., "wall_s"}]."""
    import dataclasses

    from envs.noise import make_action_noise

    settings = settings or {"nominal": {}}
    # the models the compiled rollouts carry: each kind any setting uses (its magnitudes traced)
    kinds = {}
    for models in settings.values():
        for kind, m in models.items():
            kinds.setdefault(kind, type(m)())  # all-zero magnitudes: the dataclasses' defaults
    magnitudes = {name: {kind: dataclasses.asdict(models.get(kind, zero)) for kind, zero in kinds.items()}
                  for name, models in settings.items()}
    noise = make_action_noise(noise_model)
    cells, compiled = [], []  # one Evaluator per static form: e.g. every open-loop horizon shares one
    keys = [episode_keys(seed + s, episodes) for s in range(seeds)]
    for name, dec in decoders.items():
        bid = isinstance(dec, decoding.BID)  # the one decoder that samples the weak policy too
        ev = next((ev for ev in compiled if ev.serves(dec)), None)
        if ev is None:
            ev = Evaluator(env, policy, dec, max_steps, noise, weak_policy if bid else None,
                           devices, min(batch_size, episodes), **kinds)
            compiled.append(ev)
        for setting, robust in magnitudes.items():
            for level in noise_levels:
                results, wall = [], 0.0
                for k in keys:
                    r, w = ev.episodes(params, k, level, weak_params if bid else None, decoder=dec, robust=robust)
                    results.append(r)
                    wall += w
                merged = {key: np.concatenate([r[key] for r in results]) for key in results[0]}
                summ = rollout.summarize(merged)
                cell = {"decoder": name, "setting": setting, "noise": float(level), "episodes": summ["episodes"],
                        "success_rate": summ["success_rate"], "success_ci95": summ["success_ci95"],
                        "mean_max_reward": summ.get("mean_max_reward"),
                        "mean_max_reward_ci95": summ.get("mean_max_reward_ci95"),
                        "seed_success_rates": [float(np.mean(r["success"] > 0.5)) for r in results],
                        "mean_steps_to_success": summ["mean_steps_to_success"],
                        "nan_episodes": summ["nan_episodes"], "wall_s": round(wall, 2)}
                for key, v in summ.items():
                    if key.startswith("mean_max_") and key not in cell:
                        cell[key] = v
                cells.append(cell)
                if on_cell is not None:
                    on_cell(cells)
                lo, hi = cell["success_ci95"]
                label = name if len(settings) == 1 else f"{name} [{setting}]"
                log(f"  {label:>17} noise {level:.2f}: success {cell['success_rate']:.3f} [{lo:.3f}, {hi:.3f}] "
                    f"max reward {cell['mean_max_reward']:.3f}  ({wall:.1f} s)")
    return cells


def robustness_settings(names, init_shift: float, init_yaw_deg: float, obs_noise: float) -> dict:
    """Setting names (experiments.sweep --settings) -> {name: robustness models} for `sweep`; no names: the one
    setting the magnitudes give (nominal, pose, obs or pose+obs). A ValueError names an unknown
    setting or one whose magnitudes are all 0."""
    from envs.noise import InitPerturbation, ObsNoise

    pose, obs = (init_shift > 0 or init_yaw_deg > 0), obs_noise > 0
    if not names:
        names = ["+".join(n for n, on in (("pose", pose), ("obs", obs)) if on) or "nominal"]
    out = {}
    for name in names:
        parts = [] if name == "nominal" else name.split("+")
        bad = [p for p in parts if p not in ("pose", "obs")]
        if bad or not parts and name != "nominal":
            raise ValueError(f"unknown robustness setting '{name}'; valid: nominal, pose, obs, pose+obs")
        models = {}
        if "pose" in parts:
            if not pose:
                raise ValueError(f"setting '{name}' moves the objects: give --init_shift and/or --init_yaw_deg > 0")
            models["init_perturbation"] = InitPerturbation(init_shift, init_yaw_deg)
        if "obs" in parts:
            if not obs:
                raise ValueError(f"setting '{name}' adds observation noise: give --obs_noise > 0")
            models["obs_noise"] = ObsNoise(obs_noise)
        out[name] = models
    return out


def dataset_initial_states(path: str, env, episodes: int) -> np.ndarray:
    """The first `episodes` initial object states stored by generate_demos in `path`:
    [episodes, env.init_state_size]; a one-line error if they are missing or too few."""
    from aloha_jax.data import demos

    init = demos.load(path)["initial_state"]
    size = getattr(env, "init_state_size", None)
    if size is not None and init.shape[1:] != (size,):
        raise ValueError(f"{path}: initial_state has shape {init.shape[1:]} per episode, this env starts from ({size},)")
    if init.shape[0] < episodes:
        raise ValueError(f"{path} holds {init.shape[0]} episodes' initial states, asked for {episodes}")
    return init[:episodes]


def evaluate_run(workdir, episodes=0, batch_size=0, seed=-1, decoder="", weights="", step=-1,
                 init_from="") -> dict:
    """Evaluates the run in `workdir` (defaults from its config's `eval` section) and writes
    DIR/eval.json atomically (DIR/eval_init_from.json when `init_from` names a dataset whose
    episodes' initial states the rollouts start from, e.g. the training demos); -> the summary."""
    import os

    from aloha_jax import io, runs

    commit = io.git_commit()  # before the rollouts: the code that runs them, not HEAD at the end
    cfg = runs.read_config(workdir).eval
    config, env, policy, params, step = runs.load(workdir, weights or cfg.weights, None if step < 0 else step)
    dec_name = decoder or cfg.decoder
    dec = decoding.make(dec_name, policy)
    episodes, seed = episodes or cfg.episodes, cfg.seed if seed < 0 else seed
    init = dataset_initial_states(init_from, env, episodes) if init_from else None
    summary = evaluate(env, policy, params, dec, episodes, batch_size or cfg.batch_size, seed, cfg.max_steps,
                       init=init)
    summary.update(checkpoint_step=int(step), decoder=dec_name, weights=weights or cfg.weights)
    if init_from:
        summary["init_from"] = init_from
    else:  # episodes that start from a training demo's state (same episode seed), None if unknown
        summary["train_seed_overlap"] = train_seed_overlap(config.get("dataset", ""), [seed], episodes)
    io.write_json(os.path.join(workdir, "eval_init_from.json" if init_from else "eval.json"),
                  {"config": config.to_dict(), "git_commit": commit, "summary": summary})
    return summary


def format_summary(env_name: str, s: dict) -> str:
    lo, hi = s["success_ci95"]
    extra = "".join(f", {k} {v:.3f} (95% CI {s[k + '_ci95'][0]:.3f}-{s[k + '_ci95'][1]:.3f})"
                    for k, v in s.items() if k.startswith("mean_max_") and not k.endswith("_ci95"))
    return (f"{env_name} [{s['decoder']}, step {s['checkpoint_step']}]: success {s['successes']}/{s['episodes']}"
            f" = {s['success_rate']:.3f} (95% CI {lo:.3f}-{hi:.3f}){extra}; NaN episodes {s['nan_episodes']};"
            f" {s['episodes_per_s']:.1f} episodes/s"
            + (f"; warning: {s['train_seed_overlap']} episodes start from training demos' initial states"
               if s.get("train_seed_overlap") else ""))
