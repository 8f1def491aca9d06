"""Decoder x noise-level sweep of a trained policy, every cell one fused jit over its episodes.

    python -m experiments.sweep --policy=RUN --weak_policy=RUN \\
        --decoders=open_loop,closed_loop,ema,warmstart,lowvar,temporal_ensemble,bid \\
        --noise=0,1.0,1.5 --episodes=1000 --seeds=3 --workdir=OUT

Writes OUT/results.csv, OUT/results.json ({"config", "git_commit", "card", "complete", "cells": [...]},
Wilson 95% intervals; rewritten after every cell) and OUT/success_vs_noise.png, and prints the
table. `--weak_step` picks an early checkpoint of a run as the weak policy (default: the weak
run's latest). Across hosts, one process each (docs/reproduce.md): add `--coordinator=HOST0:PORT
--num_processes=N --process_id=i`; the episodes are sharded over every host's devices, every
process computes the whole table and process 0 writes OUT.
"""

from __future__ import annotations

import os
import re

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
cli.distributed_flags()
flags.DEFINE_string("env", "", "environment the policy was trained on (checked against the run; empty: the run's)")
flags.DEFINE_string("policy", None, "strong policy: a run folder written by experiments.train", required=True)
flags.DEFINE_string("weak_policy", "", "BID's weak policy: a run folder (default: the strong run itself)")
flags.DEFINE_integer("weak_step", None, "checkpoint step of the weak run (absent: its latest; BID's 'early checkpoint')",
                     lower_bound=0)
flags.DEFINE_list("decoders", ["open_loop", "closed_loop", "ema", "temporal_ensemble", "bid"], "decoders to compare, "
                  "each a name (aloha_jax.decoding.make: open_loop@5, bid:rho=0.9, ...) or LABEL=NAME, whose cells "
                  "are labelled LABEL (e.g. bid_open_loop=bid_lerobot@5)")
flags.DEFINE_list("noise", ["0", "1.0", "1.5"], "action-noise levels (numbers >= 0) of --noise_model")
flags.DEFINE_enum("noise_model", "chunk", ["chunk", "step"], "action noise: 'chunk' "
                  "(envs.noise.ChunkNoise, the BID reference code's: from each planned prediction, t-1 included, "
                  "correlated across replans) or 'step' (ActionNoise: "
                  "differences of the executed actions, redrawn every 5 steps; much stronger)")
flags.DEFINE_integer("episodes", 100, "episodes per cell and seed", lower_bound=1)
flags.DEFINE_integer("seeds", 1, "episode-seed sets per cell", lower_bound=1)
flags.DEFINE_integer("seed", None, "first episode seed (absent: the policy run's eval.seed, whose episodes are "
                     "disjoint from the demos of generate_demos --seed 0; the same seed as the demos' starts from "
                     "their initial states); the episode-seed set: episode i starts from "
                     "utils.seeds.episode_seeds(seed, n)[i]", lower_bound=0)
flags.DEFINE_integer("batch_size", None, "episodes per jitted rollout (absent: the policy run's eval.batch_size)",
                     lower_bound=1)
flags.DEFINE_integer("max_steps", None, "steps per episode (absent: the task's episode_length)", lower_bound=1)
flags.DEFINE_integer("bid_samples", None, "BID: candidates from each policy (absent: each BID decoder's own, 15; "
                     "bid_lerobot 20)", lower_bound=1)
flags.DEFINE_integer("inference_steps", 0, "diffusion sampler steps (0: the policy's own; fewer = faster, coarser)",
                     lower_bound=0)
flags.DEFINE_enum("sampler", "", ["", "ddpm", "ddim"], "diffusion sampler ('': the policy's own; the released "
                  "Diffusion Policy samples ddpm with --inference_steps=100)")
flags.DEFINE_enum("timestep_spacing", "", ["", "leading", "trailing"], "DDIM timesteps ('': the policy's own; "
                  "'trailing' starts from t = T - 1, which few steps need)")
flags.DEFINE_enum("dtype", "", ["", "float32", "bfloat16"], "the policies' compute dtype ('': each run's own); "
                  "parameters stay float32, so one checkpoint can be evaluated in both")
flags.DEFINE_float("temperature", -1.0, "VQ-BeT's code-sampling temperature for both policies (-1: each run's own; "
                   "LeRobot samples at 0.1, BID's VQ-BeT runs at 0.5; 0: the most likely codes)")
flags.DEFINE_float("init_shift", 0.0, "robustness: objects' initial pose moved up to this far (env units: m / px)",
                   lower_bound=0.0)
flags.DEFINE_float("init_yaw_deg", 0.0, "robustness: and turned up to this many degrees", lower_bound=0.0)
flags.DEFINE_float("obs_noise", 0.0, "robustness: Gaussian noise std on the policy's non-image observations",
                   lower_bound=0.0)
flags.DEFINE_string("env_config", "", "evaluate in a changed scene: key=value overrides of the run's env config "
                    "(e.g. goal_half=(0.12,0.025) on transport_place); the observations must stay the policy's")
flags.DEFINE_list("settings", [], "robustness settings, each a cell row per decoder on one compiled rollout: nominal, "
                  "pose (--init_shift / --init_yaw_deg), obs (--obs_noise), pose+obs (empty: the one setting the "
                  "flags above give)")
flags.DEFINE_string("workdir", None, "output folder", required=True)
flags.DEFINE_bool("resume", False, "keep the cells a stopped sweep of the same config, commit and device finished "
                  "in --workdir and run only the rest (none there: run them all)")
flags.DEFINE_list("video_decoders", [], "of --decoders: write MP4s of one of the sweep's episodes under each "
                  "(e.g. closed_loop,bid), alone and side by side: the first that the last one solves and the "
                  "first does not (else the first where they differ, else episode 0)")
flags.DEFINE_float("video_noise", None, "noise level of the videos, one of --noise (absent: the largest)", lower_bound=0.0)
flags.DEFINE_bool("stack_weak", False, "BID: draw the strong and weak candidates in one sampler call over the two "
                  "parameter sets stacked (the same episodes; the weak policy must be a checkpoint of the same run)")
flags.DEFINE_bool("progress", True, "show each cell's progress (a bar on a terminal, lines otherwise)")
flags.register_validator("noise", lambda v: bool(v) and cli.nonnegative_numbers(v),
                         "--noise must be a list of numbers >= 0, e.g. 0,1.0,1.5")
flags.register_validator("decoders", bool, "--decoders must name at least one decoder, e.g. open_loop,closed_loop,bid")
FLAG_NAMES = ("env", "policy", "weak_policy", "weak_step", "decoders", "noise", "noise_model", "episodes", "seeds",
              "seed", "batch_size", "max_steps", "bid_samples", "inference_steps", "sampler", "timestep_spacing", "dtype",
              "temperature", "init_shift", "init_yaw_deg", "obs_noise", "settings", "env_config", "stack_weak")


def load_policies():
    """-> (config, env, policy, params, step, weak, weak_params, weak_step) from --policy, --weak_policy."""
    from aloha_jax import runs

    config, env, policy, params, step = runs.load(FLAGS.policy)
    if FLAGS.env and FLAGS.env != config.env:
        raise ValueError(f"--env={FLAGS.env} but the policy in {FLAGS.policy} was trained on {config.env}")
    weak_dir = FLAGS.weak_policy or FLAGS.policy
    wcfg, _, weak, weak_params, weak_step = runs.load(weak_dir, step=FLAGS.weak_step)
    if wcfg.env != config.env:
        raise ValueError(f"--weak_policy: its env {wcfg.env} differs from the strong policy's {config.env}")
    if FLAGS.inference_steps or FLAGS.sampler or FLAGS.timestep_spacing or FLAGS.dtype or FLAGS.temperature >= 0:
        policy, weak = with_overrides(policy), with_overrides(weak)
    if FLAGS.env_config:
        env = changed_scene(config, env)
    return config, env, policy, params, step, weak, weak_params, weak_step


def changed_scene(config, env):
    """The run's env with --env_config over its own env_config (later keys win); it must give the
    policy the observations it was trained on."""
    from aloha_jax import runs

    changed = config.copy_and_resolve_references()
    changed.env_config = ";".join(filter(None, [config.get("env_config", ""), FLAGS.env_config]))
    try:
        new = runs.make_env(changed)
    except ValueError as e:
        raise ValueError(f"--env_config={FLAGS.env_config}: {e}") from None
    if new.observation_size != env.observation_size:
        raise ValueError(f"--env_config={FLAGS.env_config} changes the observations ({env.observation_size} -> "
                         f"{new.observation_size}); only settings that keep the policy's inputs can change")
    return new


def with_overrides(policy):
    """The same policy computing in --dtype, for a diffusion policy sampling with --sampler /
    --inference_steps steps / --timestep_spacing, for VQ-BeT at --temperature."""
    from aloha_jax import policies

    sampling = FLAGS.inference_steps or FLAGS.sampler or FLAGS.timestep_spacing
    if sampling and "num_inference_steps" not in policy.config:
        raise ValueError(f"--sampler, --inference_steps and --timestep_spacing apply to diffusion policies; this one is "
                         f"{policy.config.name}")
    if FLAGS.temperature >= 0 and "temperature" not in policy.config:
        raise ValueError(f"--temperature applies to VQ-BeT policies; this one is {policy.config.name}")
    cfg = policy.config.copy_and_resolve_references()
    with cfg.unlocked():
        cfg.dtype = FLAGS.dtype or cfg.dtype
        if FLAGS.temperature >= 0:
            cfg.temperature = FLAGS.temperature
        if sampling:
            cfg.sampler = FLAGS.sampler or cfg.sampler
            cfg.num_inference_steps = FLAGS.inference_steps or cfg.num_inference_steps
            cfg.timestep_spacing = FLAGS.timestep_spacing or cfg.timestep_spacing
    return policies.make(cfg, policy.normalizer, policy.action_size)


def main(argv):
    del argv
    from aloha_jax import decoding, eval as evaluation, policies, runs
    from aloha_jax.eval import report
    from aloha_jax.utils import distributed, io
    from aloha_jax.utils.progress import Progress

    noise = [float(x) for x in FLAGS.noise]
    config, env, policy, params, step, weak, weak_params, weak_step = load_policies()
    # --bid_samples as BID's default: a name's own suffix (bid:num_samples=8) overrides it
    defaults = {"num_samples": FLAGS.bid_samples} if FLAGS.bid_samples else None
    make = lambda name: decoding.make(name, policy, defaults=defaults)
    specs = decoder_specs(FLAGS.decoders)
    decoders = {label: make(spec) for label, spec in specs.items()}
    video_level = check_videos(noise, specs)
    if not FLAGS.weak_policy and any(isinstance(d, decoding.BID) for d in decoders.values()):
        print(f"# BID without --weak_policy: its weak policy is the strong run itself ({FLAGS.policy}, step "
              f"{FLAGS.weak_step if FLAGS.weak_step is not None else 'latest'})")
    settings = evaluation.robustness_settings(FLAGS.settings, FLAGS.init_shift, FLAGS.init_yaw_deg, FLAGS.obs_noise)
    seed = config.eval.seed if FLAGS.seed is None else FLAGS.seed
    overlap = evaluation.train_seed_overlap(runs.read_meta(FLAGS.policy).get("train_episode_seeds"),
                                            range(seed, seed + FLAGS.seeds), FLAGS.episodes)
    print(f"# sweep {config.env}: policy {FLAGS.policy} (step {step}), weak {FLAGS.weak_policy or FLAGS.policy} "
          f"(step {weak_step}), {FLAGS.episodes} episodes x {FLAGS.seeds} seeds per cell from seed {seed}")
    if overlap:
        print(f"# warning: {overlap} of the {FLAGS.episodes * FLAGS.seeds} episodes per cell start from the initial "
              "states of training demos (same episode seeds); pick another --seed for unseen states")
    elif overlap is None:
        print("# the policy run records no demo seeds: unknown whether episodes start from training demos' states")
    # "policy": the kind ("diffusion", "vqbet", ...); the runs are "policy_run" and "weak_policy_run"
    sweep_config = dict({f: getattr(FLAGS, f) for f in FLAG_NAMES if f not in ("policy", "weak_policy")},
                        policy=config.policy.name, policy_run=FLAGS.policy, weak_policy_run=FLAGS.weak_policy or FLAGS.policy,
                        seed=seed, train_seed_overlap=overlap, noise=noise,  # as numbers: --noise=1 is --noise=1.0
                        env=config.env, policy_step=int(step), weak_step=int(weak_step),
                        policy_config=config.to_dict(), command=cli.command(), **policies.size(config.policy.to_dict()))
    # Read once, before any cell runs: a commit made while a long sweep runs must not be
    # recorded as the code that produced the cells.
    commit, card = io.git_commit(), io.card()
    progress = lambda label, total: Progress(total, f"  {label}", unit="ep-step", interval_s=30)
    recorded = {}  # the video decoders' episodes at the video level, with trajectories

    def keep(name, setting, level, result):
        if level == video_level:
            recorded[name] = result

    denoise = f"{policy.config.sampler}{policy.config.num_inference_steps}" if "sampler" in policy.config else None

    def named(cs):  # each cell says what it ran; a gate's horizon is its K_t, so none is recorded
        horizon = lambda d: None if isinstance(d, decoding.Gate) else d.replan_every
        return [{"task": config.env, "obs_type": config.obs_type, "action_horizon": horizon(decoders[c["decoder"]]),
                 "decoder_spec": specs[c["decoder"]],
                 "denoise": denoise, "dtype": policy.config.dtype,
                 **({"temperature": policy.config.temperature} if "temperature" in policy.config else {}), **c} for c in cs]

    writes = distributed.is_main()  # every process computes every cell; one writes the files

    def save_partial(cs):
        if writes:
            report.write_sweep(FLAGS.workdir, named(cs), sweep_config, commit, False, card)

    done = resumed(FLAGS.workdir, sweep_config, commit, card) if FLAGS.resume else {}
    # a video decoder's cells at the video level run again: their episodes are what the videos draw
    done = {k: c for k, c in done.items() if not (k[0] in FLAGS.video_decoders and k[2] == video_level)}
    cells = evaluation.sweep(env, policy, params, decoders, noise, FLAGS.episodes, FLAGS.seeds, seed,
                             FLAGS.batch_size or config.eval.batch_size, FLAGS.max_steps or 0, weak_policy=weak, weak_params=weak_params,
                             on_cell=save_partial,
                             noise_model=FLAGS.noise_model, settings=settings,
                             progress=progress if FLAGS.progress else None, record=set(FLAGS.video_decoders),
                             on_episodes=keep, stack_weak=FLAGS.stack_weak, done=done)
    cells = named(cells)
    if not writes:
        return 0
    report.write_sweep(FLAGS.workdir, cells, sweep_config, commit, True, card)
    report.plot_success_vs_noise(cells, os.path.join(FLAGS.workdir, "success_vs_noise.png"), config.env)
    print()
    print(report.table(cells, noise))
    if recorded:
        from aloha_jax.eval import videos

        out = videos.compare(env, {n: recorded[n] for n in FLAGS.video_decoders}, os.path.join(FLAGS.workdir, "videos"),
                             f"noise{video_level:g}")
        print(f"\nvideos of episode {out['episode']} at noise {video_level:g} ({'; '.join(out['captions'])}):")
        print("\n".join(f"  {f}" for f in out["files"]))
    return 0


def resumed(workdir: str, sweep_config: dict, commit: str, card: str) -> dict:
    """{(decoder label, setting, noise): cell with its per-episode outcomes} of the sweep results
    in `workdir` ({} where there are none); a ValueError where they were written by another
    config (the command aside), commit or device, whose cells this sweep must not take."""
    import json

    import jax

    from aloha_jax.eval import report
    from aloha_jax.utils import io

    if jax.process_count() > 1:  # each process would need the same cells to skip, from one file
        raise ValueError("--resume: runs in one process only (this sweep has "
                         f"{jax.process_count()}); give a new --workdir")
    path = os.path.join(workdir, "results.json")
    if not os.path.isfile(path):
        return {}
    old = io.read_json(path)
    now = json.loads(json.dumps(io.portable(sweep_config)))  # as results.json holds it
    differ = sorted(k for k in set(now) | set(old.get("config", {}))
                    if k != "command" and now.get(k) != old.get("config", {}).get(k))
    for what, mine, theirs in (("commit", commit, old.get("git_commit")), ("device", card, old.get("card"))):
        if mine != theirs:
            differ.append(f"{what} {theirs} (now {mine})")
    if differ:
        raise ValueError(f"--resume: {path} is another sweep's (differs in {', '.join(differ)}); give a new "
                         "--workdir or leave out --resume")
    outcomes = report.read_outcomes(workdir, old["cells"])
    return {(c["decoder"], c["setting"], float(c["noise"])): {**{k: v for k, v in c.items() if k != "outcomes"},
                                                               **({"outcomes": o} if o else {})}
            for c, o in zip(old["cells"], outcomes)}


def decoder_specs(entries) -> dict:
    """--decoders entries -> {cell label: decoder name}: NAME labels its cells NAME, LABEL=NAME
    (an '=' before any ':') labels them LABEL; a label given twice raises."""
    specs = {}
    for entry in entries:
        head, sep, tail = entry.partition("=")
        aliased = bool(sep) and ":" not in head
        label, spec = (head, tail) if aliased else (entry, entry)
        if not spec or (aliased and not re.fullmatch(r"[A-Za-z0-9_@.+-]+", label)):
            raise ValueError(f"--decoders: {entry!r} is not a decoder name or LABEL=NAME")
        if label in specs:
            raise ValueError(f"--decoders: the label {label!r} is given twice")
        specs[label] = spec
    return specs


def check_videos(noise, specs: dict) -> float | None:
    """The videos' noise level (None without --video_decoders); a ValueError names a video decoder
    (not a cell label of `specs`) or level the sweep does not run."""
    if not FLAGS.video_decoders:
        return None
    missing = [d for d in FLAGS.video_decoders if d not in specs]
    if missing:
        raise ValueError(f"--video_decoders {missing} are not in --decoders {FLAGS.decoders}")
    level = max(noise) if FLAGS.video_noise is None else FLAGS.video_noise
    if level not in noise:
        raise ValueError(f"--video_noise={FLAGS.video_noise:g} is not one of --noise {FLAGS.noise}")
    return level


if __name__ == "__main__":
    cli.run(main)
