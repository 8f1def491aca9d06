"""Sweep grids: every decoder x robustness setting x noise level on the same episodes, one
compiled rollout per decoder static form (noise levels, robustness magnitudes and open-loop
horizons are traced arguments)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any, Callable

import jax
import numpy as np

from aloha_jax import decoding
from aloha_jax.eval import report
from aloha_jax.eval.evaluator import Evaluator, episode_keys, progress_interval
from aloha_jax.eval.rollout import RolloutSpec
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


@dataclasses.dataclass(frozen=True, kw_only=True)
class Grid:
    """A sweep's grid and episodes: every decoder x robustness setting x noise level, `episodes`
    per seed for `seeds` seeds (episode seeds of seed `seed + s`, so the same episodes meet every
    decoder), `batch_size` a compiled call, `max_steps` steps each (0: the task's episode_length).
    Action noise: `noise_model` ('chunk': envs.noise.ChunkNoise, the BID reference's; 'step':
    ActionNoise) at each of `noise_levels`, traced. settings: {name: {"init_perturbation":
    InitPerturbation, "obs_noise": ObsNoise}} (None: {"nominal": {}}), the robustness models of
    `rollout.RolloutSpec`; their magnitudes are traced too (a model a setting lacks runs at
    magnitude 0), so one compile per decoder static form serves every setting and level.
    record: the decoder names whose trajectories `Hooks.on_episodes` hears; stack_weak: BID draws
    the strong and weak candidates in one sampler call (`rollout.RolloutSpec`; the same
    episodes); devices: the episodes' devices (None: every device)."""

    noise_levels: tuple[float, ...] = (0.0,)
    episodes: int
    seeds: int = 1
    seed: int = 0
    batch_size: int = 1000
    max_steps: int = 0
    noise_model: str = "chunk"
    settings: dict | None = None
    record: frozenset = frozenset()
    stack_weak: bool = False
    devices: Any = None

    def __post_init__(self):
        bad = [float(x) for x in self.noise_levels if not float(x) >= 0]
        if bad:
            raise ValueError(f"noise levels must be >= 0, got {bad}")
        for what in ("episodes", "seeds", "batch_size"):
            if getattr(self, what) < 1:
                raise ValueError(f"{what} must be >= 1, got {getattr(self, what)}")
        if self.max_steps < 0:
            raise ValueError(f"max_steps must be >= 0 (0: the task's episode_length), got {self.max_steps}")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Hooks:
    """What a sweep tells its caller. log: each cell's line; on_cell(cells): after each finished
    cell (e.g. to save partial results); progress(label, total) (optional, e.g.
    `utils.progress.Progress`): each cell's progress object, whose `update_to(n)` hears the
    episode-steps done from inside the rollout; on_episodes(name, setting, level, result)
    (optional): each cell's per-episode arrays (first seed), with the trajectories of the
    decoders in `Grid.record`."""

    log: Callable = print
    on_cell: Callable | None = None
    progress: Callable | None = None
    on_episodes: Callable | None = None


def sweep(env, policy, params, decoders: dict, grid: Grid, *, weak: tuple | None = None,
          hooks: Hooks = Hooks(), done: dict | None = None) -> list[dict]:
    """Every cell of `grid` (`Grid`) for decoders {name: Decoder}; weak: (BID's weak policy, its
    params); hooks: `Hooks`; done {(name, setting, level): cell}: cells a stopped sweep finished,
    taken as they are instead of run again (a decoder with none left to run is not compiled).
    -> cells [{"decoder", "setting", "noise", "episodes", "success_rate", "success_ci95",
    "mean_max_reward", "seed_success_rates", ..., "wall_s", "episode_set", "outcomes"}]
    (`make_cell`'s)."""
    for name, dec in decoders.items():  # every decoder fits the policy before the first cell runs
        check_fits(dec, env, policy, name)
    settings = grid.settings or {"nominal": {}}
    kinds, magnitudes = robust_magnitudes(settings)
    keys = [episode_keys(grid.seed + s, grid.episodes) for s in range(grid.seeds)]
    done = done or {}
    cells, compiled = [], []  # one Evaluator per static form: e.g. every open-loop horizon shares one
    for name, dec in decoders.items():
        bid = isinstance(dec, decoding.BID)  # the one decoder that samples the weak policy too
        pending = any((name, st, float(lv)) not in done for st in magnitudes for lv in grid.noise_levels)
        ev = next((ev for ev in compiled if ev.serves(dec) and ev.record == (name in grid.record)), None)
        if ev is None and pending:
            ev = _evaluator(env, policy, dec, grid, weak[0] if bid and weak else None, name in grid.record,
                            hooks.progress is not None, kinds)
            compiled.append(ev)
        for setting, robust in magnitudes.items():
            for level in grid.noise_levels:
                label = name if len(settings) == 1 else f"{name} [{setting}]"
                if (name, setting, float(level)) in done:
                    cells.append(done[(name, setting, float(level))])
                    hooks.log(_cell_line(cells[-1], label) + "  (resumed)")
                    continue
                bar = hooks.progress and hooks.progress(f"{label} noise {level:.2f}", len(keys) * grid.episodes * ev.steps)
                runs = _cell_runs(ev, params, keys, level, weak[1] if bid and weak else None, dec, robust, bar)
                episodes_of = episode_set(env, grid.seed, grid.seeds, grid.episodes, ev.steps, grid.noise_model, robust)
                cells.append(make_cell(name, setting, level, [r for r, _ in runs], sum(w for _, w in runs),
                                       env.unwrapped.success_within, env.unwrapped.dt, episodes_of))
                if hooks.on_episodes is not None:
                    hooks.on_episodes(name, setting, level, runs[0][0])
                if hooks.on_cell is not None:
                    hooks.on_cell(cells)
                hooks.log(_cell_line(cells[-1], label))
    return cells


def _evaluator(env, policy, dec, grid: Grid, weak_policy, record: bool, progress: bool, kinds: dict) -> Evaluator:
    """The compiled rollout of one decoder static form for `grid`'s cells (`kinds`: the robustness
    models it carries, `robust_magnitudes`')."""
    steps = grid.max_steps or int(env.config.episode_length)
    spec = RolloutSpec(num_steps=steps, noise=make_action_noise(grid.noise_model), record=record,
                       weak_policy=weak_policy, every=progress_interval(steps) if progress else 0,
                       stack_weak=grid.stack_weak and weak_policy is not None, **kinds)
    return Evaluator(env, policy, dec, spec, devices=grid.devices, batch_size=min(grid.batch_size, grid.episodes))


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
    """Setting names (experiments.sweep --config.settings) -> {name: robustness models} for `sweep`; no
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
                raise ValueError(f"setting '{name}' moves the objects: give config.init_shift and/or config.init_yaw_deg > 0")
            models["init_perturbation"] = InitPerturbation(init_shift, init_yaw_deg)
        if "obs" in parts:
            if not obs:
                raise ValueError(f"setting '{name}' adds observation noise: give config.obs_noise > 0")
            models["obs_noise"] = ObsNoise(obs_noise)
        out[name] = models
    return out
