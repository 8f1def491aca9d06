"""Decoder x noise-level sweep of a trained policy, every cell one fused jit over its episodes.

    python -m experiments.sweep --env=pusht --policy=DIR --weak_policy=DIR \\
        --decoders=open_loop,closed_loop,ema,warmstart,lowvar,temporal_ensemble,bid \\
        --noise=0,1.0,1.5 --episodes=1000 --seeds=3 --workdir=OUT

Writes OUT/results.csv, OUT/results.json ({"config", "git_commit", "cells": [...]}, Wilson 95%
intervals) and OUT/success_vs_noise.png, and prints the table. `--weak_step` picks an early
checkpoint of a run as the weak policy (default: the weak run's latest).
"""

from __future__ import annotations

import os
import sys

from absl import app, flags

FLAGS = flags.FLAGS
flags.DEFINE_string("env", "", "environment the policy was trained on (checked against the run; empty: the run's)")
flags.DEFINE_string("policy", None, "strong policy: a run folder written by experiments.train", required=True)
flags.DEFINE_string("weak_policy", "", "BID's weak policy: a run folder (default: the strong run itself)")
flags.DEFINE_integer("weak_step", -1, "checkpoint step of the weak run (-1: its latest; BID's 'early checkpoint')")
flags.DEFINE_list("decoders", ["open_loop", "closed_loop", "ema", "temporal_ensemble", "bid"], "decoders to compare")
flags.DEFINE_list("noise", ["0", "1.0", "1.5"], "action-noise levels of --noise_model")
flags.DEFINE_enum("noise_model", "chunk", ["chunk", "step"], "action noise: 'chunk' (envs.noise.ChunkNoise, the BID "
                  "reference code's: from each planned chunk, correlated across replans) or 'step' (ActionNoise: "
                  "differences of the executed actions, redrawn every 5 steps; much stronger)")
flags.DEFINE_integer("episodes", 100, "episodes per cell and seed")
flags.DEFINE_integer("seeds", 1, "episode-seed sets per cell")
flags.DEFINE_integer("seed", -1, "first episode seed (-1: the policy run's eval.seed, whose episodes are "
                     "disjoint from the demos of generate_demos --seed 0; the same seed as the demos' starts from "
                     "their initial states)")
flags.DEFINE_integer("batch_size", 1000, "episodes per jitted rollout")
flags.DEFINE_integer("max_steps", 0, "steps per episode (0: the task's episode_length)")
flags.DEFINE_integer("bid_samples", 15, "BID: candidates from each policy")
flags.DEFINE_integer("inference_steps", 0, "diffusion sampler steps (0: the policy's own; fewer = faster, coarser)")
flags.DEFINE_float("init_shift", 0.0, "robustness: objects' initial pose moved up to this far (env units: m / px)")
flags.DEFINE_float("init_yaw_deg", 0.0, "robustness: and turned up to this many degrees")
flags.DEFINE_float("obs_noise", 0.0, "robustness: Gaussian noise std on the policy's non-image observations")
flags.DEFINE_list("settings", [], "robustness settings, each a cell row per decoder on one compiled rollout: nominal, "
                  "pose (--init_shift / --init_yaw_deg), obs (--obs_noise), pose+obs (empty: the one setting the "
                  "flags above give)")
flags.DEFINE_string("workdir", None, "output folder", required=True)


def main(argv):
    del argv
    from absl import logging

    logging.set_verbosity(logging.WARNING)
    import csv
    import io as stdio

    from aloha_jax import decoding, evaluate, io, runs

    try:
        noise = [float(x) for x in FLAGS.noise]
    except ValueError:
        print(f"error: --noise must be numbers, got {FLAGS.noise}", file=sys.stderr)
        return 2
    try:
        config, env, policy, params, step = runs.load(FLAGS.policy, runs.read_config(FLAGS.policy).eval.weights)
        if FLAGS.env and FLAGS.env != config.env:
            raise ValueError(f"--env={FLAGS.env} but the policy in {FLAGS.policy} was trained on {config.env}")
        weak_dir = FLAGS.weak_policy or FLAGS.policy
        wcfg, _, weak, weak_params, weak_step = runs.load(weak_dir, runs.read_config(weak_dir).eval.weights,
                                                          None if FLAGS.weak_step < 0 else FLAGS.weak_step)
        if wcfg.env != config.env:
            raise ValueError(f"weak policy env {wcfg.env} differs from the strong policy's {config.env}")
        if FLAGS.inference_steps > 0:
            from aloha_jax import policies

            def fewer(p):
                cfg = p.config.copy_and_resolve_references()
                with cfg.unlocked():
                    cfg.num_inference_steps = FLAGS.inference_steps
                return policies.make(cfg, p.normalizer, p.action_size)
            policy, weak = fewer(policy), fewer(weak)
        decoders = {}
        for name in FLAGS.decoders:
            # --bid_samples as BID's default: a name's own suffix (bid:num_samples=8) overrides it
            decoders[name] = decoding.make(name, policy, defaults={"num_samples": FLAGS.bid_samples})
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    seed = config.eval.seed if FLAGS.seed < 0 else FLAGS.seed
    overlap = evaluate.train_seed_overlap(config.get("dataset", ""), range(seed, seed + FLAGS.seeds), FLAGS.episodes)
    print(f"# sweep {config.env}: policy {FLAGS.policy} (step {step}), weak {weak_dir} (step {weak_step}), "
          f"{FLAGS.episodes} episodes x {FLAGS.seeds} seeds per cell from seed {seed}")
    if overlap:
        print(f"# warning: {overlap} of the {FLAGS.episodes * FLAGS.seeds} episodes per cell start from the initial "
              f"states of training demos in {config.dataset} (same episode seeds); pick another --seed for "
              "unseen states")
    try:
        settings = evaluate.robustness_settings(FLAGS.settings, FLAGS.init_shift, FLAGS.init_yaw_deg, FLAGS.obs_noise)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    flag_values = {f: getattr(FLAGS, f) for f in ("env", "policy", "weak_policy", "weak_step", "decoders", "noise", "noise_model",
                                                   "episodes", "seeds", "seed", "batch_size", "max_steps", "bid_samples",
                                                   "inference_steps", "init_shift", "init_yaw_deg", "obs_noise", "settings")}
    sweep_config = dict(flag_values, seed=seed, train_seed_overlap=overlap, env=config.env, policy_step=int(step),
                        weak_step=int(weak_step),
                        policy_config=config.to_dict(), command=" ".join(sys.argv))
    # Read once, before any cell runs: a commit made while a long sweep runs must not be
    # recorded as the code that produced the cells.
    commit = io.git_commit()

    def save(cells, complete: bool):
        """results.csv / results.json so far (atomic); `complete` is false until every cell ran, so
        a sweep cut short (a lease, a kill) keeps the cells it finished."""
        os.makedirs(FLAGS.workdir, exist_ok=True)
        cols = ["decoder", "setting", "noise", "episodes", "success_rate", "success_lo", "success_hi", "mean_max_reward", "wall_s"]
        buf = stdio.StringIO()
        w = csv.writer(buf)
        w.writerow(cols)
        for c in cells:
            w.writerow([c["decoder"], c["setting"], c["noise"], c["episodes"], f"{c['success_rate']:.4f}",
                        f"{c['success_ci95'][0]:.4f}", f"{c['success_ci95'][1]:.4f}", f"{c['mean_max_reward']:.4f}",
                        c["wall_s"]])
        with io.atomic_path(os.path.join(FLAGS.workdir, "results.csv")) as tmp:
            with open(tmp, "w") as f:
                f.write(buf.getvalue())
        io.write_json(os.path.join(FLAGS.workdir, "results.json"),
                      {"config": sweep_config, "git_commit": commit, "complete": complete, "cells": cells})

    try:
        cells = evaluate.sweep(env, policy, params, decoders, noise, FLAGS.episodes, FLAGS.seeds, seed,
                               FLAGS.batch_size, FLAGS.max_steps, weak_policy=weak, weak_params=weak_params,
                               on_cell=lambda cs: save(cs, False), noise_model=FLAGS.noise_model, settings=settings)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    save(cells, True)
    plot(cells, os.path.join(FLAGS.workdir, "success_vs_noise.png"), config.env)
    print()
    print(table(cells, noise))
    return 0


def series(cells) -> list[tuple[str, dict]]:
    """One (label, {noise: cell}) per decoder and robustness setting, in the cells' order; the
    label names the setting only where the cells hold several."""
    keys = list(dict.fromkeys((c["decoder"], c.get("setting", "nominal")) for c in cells))
    several = len({s for _, s in keys}) > 1
    return [(f"{name} [{setting}]" if several else name,
             {c["noise"]: c for c in cells if (c["decoder"], c.get("setting", "nominal")) == (name, setting)})
            for name, setting in keys]


def table(cells, noise) -> str:
    """Markdown: one row per decoder (and robustness setting, where there are several), one column
    per noise level: 'success [lo, hi] / mean max reward'."""
    head = "| decoder | " + " | ".join(f"noise {n:g}" for n in noise) + " |"
    lines = [head, "|---|" + "---:|" * len(noise)]
    for label, by_noise in series(cells):
        row = []
        for n in noise:
            c = by_noise[n]
            row.append(f"{c['success_rate']:.3f} [{c['success_ci95'][0]:.3f}, {c['success_ci95'][1]:.3f}]"
                       f" / {c['mean_max_reward']:.3f}")
        lines.append(f"| {label} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def plot(cells, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from aloha_jax import io

    fig, ax = plt.subplots(figsize=(6, 4))
    for label, by_noise in series(cells):
        cs = [by_noise[n] for n in sorted(by_noise)]
        x = [c["noise"] for c in cs]
        y = [c["success_rate"] for c in cs]
        # max(0, .): a Wilson bound can sit a rounding error past the rate at 0 or 1.
        lo = [max(0.0, c["success_rate"] - c["success_ci95"][0]) for c in cs]
        hi = [max(0.0, c["success_ci95"][1] - c["success_rate"]) for c in cs]
        ax.errorbar(x, y, yerr=[lo, hi], marker="o", capsize=3, label=label)
    ax.set_xlabel("action noise level")
    ax.set_ylabel("success rate (95% CI)")
    ax.set_title(title)
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with io.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    app.run(main)
