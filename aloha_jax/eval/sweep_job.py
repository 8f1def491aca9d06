"""A sweep job from its config (`experiments/configs/sweep.py`): load the strong and weak
policies, make the decoders, run the grid (`sweep.sweep`), write the results folder (results.csv,
results.json with the whole config, the commit and the card, episodes.npz, the plot, videos).

Every error in a config reaches the caller as a one-line ValueError naming the entry."""

from __future__ import annotations

import json
import os
import re

from aloha_jax import decoding, policies, runs
from aloha_jax.eval import report
from aloha_jax.eval.evaluator import train_seed_overlap
from aloha_jax.eval.sweep import Grid, Hooks, robustness_settings, sweep
from aloha_jax.utils import distributed, io, overrides
from aloha_jax.utils.progress import Progress
from envs.base import apply_overrides

_NONNEG = ("init_shift", "init_yaw_deg", "obs_noise")
_POSITIVE = ("episodes", "seeds", "batch_size", "max_steps", "bid_samples")


def split(text: str) -> list[str]:
    """A comma-separated config entry -> its items (blank ones dropped)."""
    return [t.strip() for t in (text or "").split(",") if t.strip()]


def check(config) -> list[float]:
    """The one-line ValueError of the first bad entry of a sweep config; -> its noise levels."""
    if not config.policy:
        raise ValueError("config.policy: required, a run folder written by experiments.train")
    if not split(config.decoders):
        raise ValueError("config.decoders: name at least one decoder, e.g. open_loop,closed_loop,bid")
    try:
        noise = [float(x) for x in split(config.noise)]
    except ValueError:
        noise = []
    if not noise or any(not x >= 0 for x in noise):
        raise ValueError(f"config.noise={config.noise!r}: must be a list of numbers >= 0, e.g. 0,1.0,1.5")
    if config.noise_model not in ("chunk", "step"):
        raise ValueError(f"config.noise_model={config.noise_model!r}: valid: chunk, step")
    for key in _POSITIVE:
        if config[key] is not None and config[key] < 1:
            raise ValueError(f"config.{key}={config[key]}: must be >= 1")
    for key in ("seed", "weak_step", *_NONNEG):
        if config[key] is not None and config[key] < 0:
            raise ValueError(f"config.{key}={config[key]}: must be >= 0")
    return noise


def load_policies(config):
    """-> (run config, env, policy, params, step, weak policy, weak params, weak step)."""
    run, env, policy, params, step = runs.load(config.policy)
    if config.env and config.env != run.env:
        raise ValueError(f"config.env={config.env} but the policy in {config.policy} was trained on {run.env}")
    wcfg, _, weak, weak_params, weak_step = runs.load(config.weak_policy or config.policy, step=config.weak_step)
    if wcfg.env != run.env:
        raise ValueError(f"config.weak_policy: its env {wcfg.env} differs from the strong policy's {run.env}")
    if config.policy_overrides:
        policy, weak = (with_overrides(p, config.policy_overrides) for p in (policy, weak))
    if config.env_config:
        env = changed_scene(run, env, config.env_config)
    return run, env, policy, params, step, weak, weak_params, weak_step


def with_overrides(policy, text: str):
    """The same policy with "key=value;key=value" over its config (e.g. its sampler, steps,
    dtype, temperature); parameters are untouched, so one checkpoint serves every setting."""
    what = f"config.policy_overrides ({policy.config.name} policy)"
    cfg = apply_overrides(policy.config, overrides.parse(policy.config, text, what), what)
    return policies.make(cfg, policy.normalizer, policy.action_size)


def changed_scene(run, env, text: str):
    """The run's env with `text` over its own env_config (later keys win); it must give the
    policy the observations it was trained on."""
    changed = run.copy_and_resolve_references()
    changed.env_config = ";".join(filter(None, [run.get("env_config", ""), text]))
    try:
        new = runs.make_env(changed)
    except ValueError as e:
        raise ValueError(f"config.env_config={text}: {e}") from None
    if new.observation_size != env.observation_size:
        raise ValueError(f"config.env_config={text} changes the observations ({env.observation_size} -> "
                         f"{new.observation_size}); only settings that keep the policy's inputs can change")
    return new


def decoder_specs(entries) -> dict:
    """config.decoders entries -> {cell label: decoder name}: NAME labels its cells NAME,
    LABEL=NAME (an '=' before any ':') labels them LABEL; a label given twice raises."""
    specs = {}
    for entry in entries:
        head, sep, tail = entry.partition("=")
        aliased = bool(sep) and ":" not in head
        label, spec = (head, tail) if aliased else (entry, entry)
        if not spec or (aliased and not re.fullmatch(r"[A-Za-z0-9_@.+-]+", label)):
            raise ValueError(f"config.decoders: {entry!r} is not a decoder name or LABEL=NAME")
        if label in specs:
            raise ValueError(f"config.decoders: the label {label!r} is given twice")
        specs[label] = spec
    return specs


def video_level(config, noise: list[float], specs: dict) -> float | None:
    """The videos' noise level (None without video decoders); a ValueError names a video decoder
    (not a cell label of `specs`) or level the sweep does not run."""
    names = split(config.video_decoders)
    if not names:
        return None
    missing = [d for d in names if d not in specs]
    if missing:
        raise ValueError(f"config.video_decoders {missing} are not in config.decoders {list(specs)}")
    level = max(noise) if config.video_noise is None else config.video_noise
    if level not in noise:
        raise ValueError(f"config.video_noise={level:g} is not one of config.noise {noise}")
    return level


def resumed(workdir: str, recorded: dict, commit: str, card: str) -> dict:
    """{(decoder label, setting, noise): cell with its per-episode outcomes} of the sweep results
    in `workdir` ({} where there are none); a ValueError where they were written by another
    config (the command aside), commit or device, whose cells this sweep must not take."""
    import jax

    if jax.process_count() > 1:  # each process would need the same cells to skip, from one file
        raise ValueError(f"resume: runs in one process only (this sweep has {jax.process_count()}); give a new workdir")
    path = os.path.join(workdir, "results.json")
    if not os.path.isfile(path):
        return {}
    old = io.read_json(path)
    now = json.loads(json.dumps(io.portable(recorded)))  # as results.json holds it
    differ = sorted(k for k in set(now) | set(old.get("config", {}))
                    if k != "command" and now.get(k) != old.get("config", {}).get(k))
    for what, mine, theirs in (("commit", commit, old.get("git_commit")), ("device", card, old.get("card"))):
        if mine != theirs:
            differ.append(f"{what} {theirs} (now {mine})")
    if differ:
        raise ValueError(f"resume: {path} is another sweep's (differs in {', '.join(differ)}); give a new "
                         "workdir or leave out resume")
    outcomes = report.read_outcomes(workdir, old["cells"])
    return {(c["decoder"], c["setting"], float(c["noise"])): {**{k: v for k, v in c.items() if k != "outcomes"},
                                                               **({"outcomes": o} if o else {})}
            for c, o in zip(old["cells"], outcomes)}


def _describe(run, policy, decoders: dict, specs: dict):
    """-> named(cells): each cell with what it ran (task, horizon, decoder spec, sampler, dtype);
    a gate's horizon is its K_t, so none is recorded."""
    denoise = f"{policy.config.sampler}{policy.config.num_inference_steps}" if "sampler" in policy.config else None
    extra = {"temperature": policy.config.temperature} if "temperature" in policy.config else {}
    horizon = lambda d: None if isinstance(d, decoding.Gate) else d.replan_every
    return lambda cells: [{"task": run.env, "obs_type": run.obs_type, "action_horizon": horizon(decoders[c["decoder"]]),
                           "decoder_spec": specs[c["decoder"]], "denoise": denoise, "dtype": policy.config.dtype,
                           **extra, **c} for c in cells]


def run(config, workdir: str, *, resume: bool = False, progress: bool = True, command: str = "",
        log=print) -> list[dict]:
    """Runs the sweep `config` describes and writes its results into `workdir` (process 0 of
    several; every process computes every cell), results.json rewritten after every cell ->
    the cells. resume: keep the cells a stopped sweep of the same config, commit and device
    finished in `workdir` and run only the rest; command: recorded beside the config."""
    noise = check(config)
    run_cfg, env, policy, params, step, weak, weak_params, weak_step = load_policies(config)
    defaults = {"num_samples": config.bid_samples} if config.bid_samples else None
    specs = decoder_specs(split(config.decoders))
    decoders = {label: decoding.make(spec, policy, defaults=defaults) for label, spec in specs.items()}
    level = video_level(config, noise, specs)
    settings = robustness_settings(split(config.settings), config.init_shift, config.init_yaw_deg, config.obs_noise)
    seed = run_cfg.eval.seed if config.seed is None else config.seed
    overlap = train_seed_overlap(runs.read_meta(config.policy).get("train_episode_seeds"),
                                 range(seed, seed + config.seeds), config.episodes)
    _announce(config, run_cfg, step, weak_step, seed, overlap, decoders, log)
    recorded = dict(config.to_dict(), policy=run_cfg.policy.name, policy_run=config.policy,
                    weak_policy_run=config.weak_policy or config.policy, decoders=split(config.decoders),
                    noise=noise, settings=split(config.settings), video_decoders=split(config.video_decoders),
                    seed=seed, train_seed_overlap=overlap, env=run_cfg.env, policy_step=int(step),
                    weak_step=int(weak_step), policy_config=run_cfg.to_dict(), command=command,
                    **policies.size(run_cfg.policy.to_dict()))
    # Read once, before any cell runs: a commit made while a long sweep runs must not be
    # recorded as the code that produced the cells.
    commit, card = io.git_commit(), io.card()
    named, writes = _describe(run_cfg, policy, decoders, specs), distributed.is_main()
    videos_of, kept = split(config.video_decoders), {}
    done = resumed(workdir, recorded, commit, card) if resume else {}
    # a video decoder's cells at the video level run again: their episodes are what the videos draw
    done = {k: c for k, c in done.items() if not (k[0] in videos_of and k[2] == level)}
    write = lambda cs, complete=False: writes and report.write_sweep(workdir, named(cs), recorded, commit, complete, card)
    grid = Grid(noise_levels=tuple(noise), episodes=config.episodes, seeds=config.seeds, seed=seed,
                batch_size=config.batch_size or run_cfg.eval.batch_size, max_steps=config.max_steps or 0,
                noise_model=config.noise_model, settings=settings, record=frozenset(videos_of),
                stack_weak=config.stack_weak)
    hooks = Hooks(log=log, on_cell=write, on_episodes=lambda n, s, lv, r: kept.update({n: r}) if lv == level else None,
                  progress=(lambda label, total: Progress(total, f"  {label}", unit="ep-step", interval_s=30))
                  if progress else None)
    raw = sweep(env, policy, params, decoders, grid, weak=(weak, weak_params), hooks=hooks, done=done)
    cells = named(raw)
    if writes:
        write(raw, True)
        _outputs(workdir, cells, env, noise, {n: kept[n] for n in videos_of if n in kept}, level, log)
    return cells


def _announce(config, run_cfg, step, weak_step, seed, overlap, decoders, log) -> None:
    """The sweep's first lines: what runs, the weak policy BID falls back to, seed overlaps."""
    if not config.weak_policy and any(isinstance(d, decoding.BID) for d in decoders.values()):
        log(f"# BID without config.weak_policy: its weak policy is the strong run itself ({config.policy}, step "
            f"{config.weak_step if config.weak_step is not None else 'latest'})")
    log(f"# sweep {run_cfg.env}: policy {config.policy} (step {step}), weak {config.weak_policy or config.policy} "
        f"(step {weak_step}), {config.episodes} episodes x {config.seeds} seeds per cell from seed {seed}")
    if overlap:
        log(f"# warning: {overlap} of the {config.episodes * config.seeds} episodes per cell start from the initial "
            "states of training demos (same episode seeds); pick another config.seed for unseen states")
    elif overlap is None:
        log("# the policy run records no demo seeds: unknown whether episodes start from training demos' states")


def _outputs(workdir, cells, env, noise, kept: dict, level, log) -> None:
    """The plot, the table and the videos (`kept`: the video decoders' recorded episodes)."""
    report.plot_success_vs_noise(cells, os.path.join(workdir, "success_vs_noise.png"), cells[0]["task"])
    log("")
    log(report.table(cells, noise))
    if kept:
        from aloha_jax.eval import videos

        out = videos.compare(env, kept, os.path.join(workdir, "videos"), f"noise{level:g}")
        log(f"\nvideos of episode {out['episode']} at noise {level:g} ({'; '.join(out['captions'])}):")
        log("\n".join(f"  {f}" for f in out["files"]))
