"""Sweep grids: every decoder x robustness setting x noise level on the same episodes, one
compiled rollout per decoder static form (noise levels, robustness magnitudes and open-loop
horizons are traced arguments)."""

from __future__ import annotations

import dataclasses
import hashlib
import json

import jax
import numpy as np

from aloha_jax import decoding
from aloha_jax.eval import report
from aloha_jax.eval.evaluator import Evaluator, episode_keys, progress_interval
from envs.noise import InitPerturbation, ObsNoise, make_action_noise


def robust_magnitudes(settings: dict) -> tuple[dict, dict]:
    """settings {name: {model kind: model}} -> (the models the compiled rollouts carry, one per
    kind any setting uses, at magnitude 0; {setting: {kind: {field: magnitude}}}, a kind a
    setting lacks at 0, which leaves its episodes as without the model)."""
    kinds = {}
    for models in settings.values():
        for kind, m in models.items():
            kinds.setdefault(kind, type(m)())  # all-zero magnitudes: the dataclasses' defaults
    magnitudes = {name: {kind: dataclasses.asdict(models.get(kind, zero)) for kind, zero in kinds.items()}
                  for name, models in settings.items()}
    return kinds, magnitudes


# Per-episode outcomes a cell keeps (report.write_sweep stores them beside results.json), so
# that two cells run on the same episodes can be compared pair by pair.
OUTCOMES = {"success": np.uint8, "steps_to_success": np.int32, "nan": np.uint8}


def episode_set(env, seed: int, seeds: int, episodes: int, steps: int, noise_model: str, robust: dict) -> str:
    """What fixes a cell's episodes: cells with the same string (and noise level) ran the same
    starts from the same random streams (reset, noise, observation noise), episode by episode;
    `robust`: the cell's robustness magnitudes ({model: {field: value}})."""
    digest = lambda x: hashlib.sha1(json.dumps(x, sort_keys=True, default=str).encode()).hexdigest()[:10]
    return (f"seed={seed};seeds={seeds};episodes={episodes};steps={steps};noise_model={noise_model};"
            f"env={digest(env.config.to_dict())};robust={digest(robust)}")


def make_cell(name: str, setting: str, level: float, results: list[dict], wall: float,
              within: tuple[int, ...] = (), dt: float = 0.0, episodes_of: str = "") -> dict:
    """One cell of the grid from its per-seed result arrays (`within`, `dt`: `report.summarize`'s;
    `episodes_of`: `episode_set`'s string). The cell's "outcomes" are its per-episode arrays
    [seeds * episodes], seed by seed, each seed's episodes in order: success, steps to success,
    NaN, and every max metric."""
    merged = {key: np.concatenate([r[key] for r in results]) for key in results[0]}
    summ = report.summarize(merged, within, dt)
    cell = {"decoder": name, "setting": setting, "noise": float(level), "episodes": summ["episodes"],
            "success_rate": summ["success_rate"], "success_ci95": summ["success_ci95"],
            "mean_max_reward": summ.get("mean_max_reward"), "mean_max_reward_ci95": summ.get("mean_max_reward_ci95"),
            "seed_success_rates": [float(np.mean(r["success"] > 0.5)) for r in results],
            "mean_steps_to_success": summ["mean_steps_to_success"], "nan_episodes": summ["nan_episodes"],
            "wall_s": round(wall, 2), "episode_set": episodes_of,
            "outcomes": {k: np.asarray(v, OUTCOMES.get(k, np.float32)) for k, v in merged.items()
                         if k in OUTCOMES or (k.startswith("max_") and np.ndim(v) == 1)}}
    cell.update({k: v for k, v in summ.items()
                 if k.startswith(("mean_max_", "success_within_", "mean_time_", "std_time_")) and k not in cell})
    return cell


def sweep(env, policy, params, decoders: dict, noise_levels, episodes: int, seeds: int, seed: int = 0,
          batch_size: int = 1000, max_steps: int = 0, weak_policy=None, weak_params=None, devices=None,
          log=print, on_cell=None, noise_model: str = "chunk", settings: dict | None = None,
          progress=None, record=(), on_episodes=None, stack_weak: bool = False, done=None) -> list[dict]:
    """Every decoder x robustness setting x noise level, `episodes` per seed for `seeds` seeds
    (episode seeds of seed `seed + s`, so the same episodes meet every decoder). decoders: {name:
    Decoder}. Action noise: `noise_model` ('chunk': envs.noise.ChunkNoise, the BID reference's;
    'step': ActionNoise) with the level traced. settings: {name: {"init_perturbation":
    InitPerturbation, "obs_noise": ObsNoise}} (default {"nominal": {}}), the robustness models of
    `rollout.make_rollout`; their magnitudes are traced too (a model a setting lacks runs at
    magnitude 0), so one compile per decoder static form serves every setting and level.
    `on_cell(cells)` is called after each finished cell (e.g. to save partial results);
    `progress(label, total)` (optional, e.g. `utils.progress.Progress`) makes each cell's progress
    object, whose `update_to(n)` hears the episode-steps done from inside the rollout;
    `on_episodes(name, setting, level, result)` (optional) hears each cell's per-episode arrays
    (first seed), with the trajectories (`rollout.make_rollout`'s `record`) of the decoders named
    in `record`; `stack_weak`: BID draws the strong and weak candidates in one sampler call
    (`rollout.make_rollout`; the same episodes). `done` {(name, setting, level): cell}: cells a
    stopped sweep finished, taken as they are instead of run again (a decoder with none left to
    run is not compiled).
    -> cells [{"decoder", "setting", "noise", "episodes", "success_rate", "success_ci95",
    "mean_max_reward", "seed_success_rates", ..., "wall_s", "episode_set", "outcomes"}]
    (`make_cell`'s)."""
    bad = [float(x) for x in noise_levels if not float(x) >= 0]
    if bad:
        raise ValueError(f"noise levels must be >= 0, got {bad}")
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    for name, dec in decoders.items():  # every decoder fits the policy before the first cell runs
        check_fits(dec, env, policy, name)
    settings = settings or {"nominal": {}}
    kinds, magnitudes = robust_magnitudes(settings)
    noise = make_action_noise(noise_model)
    keys = [episode_keys(seed + s, episodes) for s in range(seeds)]
    done = done or {}
    cells, compiled = [], []  # one Evaluator per static form: e.g. every open-loop horizon shares one
    for name, dec in decoders.items():
        bid = isinstance(dec, decoding.BID)  # the one decoder that samples the weak policy too
        pending = any((name, st, float(lv)) not in done for st in magnitudes for lv in noise_levels)
        ev = next((ev for ev in compiled if ev.serves(dec) and ev.record == (name in record)), None)
        if ev is None and pending:
            steps = max_steps or int(env.config.episode_length)
            ev = Evaluator(env, policy, dec, max_steps, noise, weak_policy if bid else None, devices,
                           min(batch_size, episodes), progress_interval(steps) if progress else 0,
                           name in record, stack_weak and bid and weak_policy is not None, **kinds)
            compiled.append(ev)
        for setting, robust in magnitudes.items():
            for level in noise_levels:
                label = name if len(settings) == 1 else f"{name} [{setting}]"
                if (name, setting, float(level)) in done:
                    cells.append(done[(name, setting, float(level))])
                    log(_cell_line(cells[-1], label) + "  (resumed)")
                    continue
                runs = _cell_runs(ev, params, keys, level, weak_params if bid else None, dec, robust,
                                  progress and progress(f"{label} noise {level:.2f}", len(keys) * episodes * ev.steps))
                episodes_of = episode_set(env, seed, seeds, episodes, ev.steps, noise_model, robust)
                cells.append(make_cell(name, setting, level, [r for r, _ in runs], sum(w for _, w in runs),
                                       env.unwrapped.success_within, env.unwrapped.dt, episodes_of))
                if on_episodes is not None:
                    on_episodes(name, setting, level, runs[0][0])
                if on_cell is not None:
                    on_cell(cells)
                log(_cell_line(cells[-1], label))
    return cells


def _cell_runs(ev, params, keys, level, weak_params, dec, robust, bar) -> list:
    """One cell's (results, wall seconds) per seed's keys, reporting to `bar` (or None)."""
    runs = []
    for i, k in enumerate(keys):
        done = i * k.shape[0] * ev.steps
        tick = None if not bar else (lambda n, done=done: bar.update_to(done + n))
        runs.append(ev.episodes(params, k, level, weak_params, decoder=dec, robust=robust, progress=tick))
    if bar:
        bar.close()
    return runs


def check_fits(decoder, env, policy, name: str) -> None:
    """A one-line ValueError where `decoder` does not fit the policy (e.g. an action horizon past
    its chunk); abstract, so nothing is computed."""
    try:
        jax.eval_shape(lambda: decoder.init(env.action_size, policy.chunk_size))
    except ValueError as e:
        raise ValueError(f"decoder {name!r}: {e}") from None


def _cell_line(cell: dict, label: str) -> str:
    lo, hi = cell["success_ci95"]
    return (f"  {label:>17} noise {cell['noise']:.2f}: success {cell['success_rate']:.3f} [{lo:.3f}, {hi:.3f}] "
            f"max reward {cell['mean_max_reward']:.3f}  ({cell['wall_s']:.1f} s)")


def robustness_settings(names, init_shift: float, init_yaw_deg: float, obs_noise: float) -> dict:
    """Setting names (experiments.sweep --settings) -> {name: robustness models} for `sweep`; no
    names: the one setting the magnitudes give (nominal, pose, obs or pose+obs). A ValueError
    names an unknown setting, one whose magnitudes are all 0, or a negative magnitude."""
    for what, v in (("init_shift", init_shift), ("init_yaw_deg", init_yaw_deg), ("obs_noise", obs_noise)):
        if v < 0:
            raise ValueError(f"{what} must be >= 0, got {v}")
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
