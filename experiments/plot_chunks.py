"""K_t over an episode of an adaptive policy (the paper's Figures 4 and 6), and the chosen K per
reward stage over many episodes.

    python -m experiments.plot_chunks --policy=RUN --episodes=100 --out=OUT

Rolls out --episodes episodes of the run with the adaptive gate (one fused jit, `record=True`),
writes OUT/chunk_sizes.png (K_t and the reward over the representative episode: the first
successful one, else episode 0) and OUT/chunk_sizes.json ({"config", "git_commit",
"representative": {"episode", "success", "chunk_size" [T], "reward" [T]},
"by_stage": {stage: {"steps", K: fraction}}}). A stage is the env's reward at that step (ALOHA:
0..4; Push-T: coverage rounded down to tenths); steps after an episode's first success are left
out, as the episode has stopped there.
"""

from __future__ import annotations

import os
import sys

from absl import app, flags

FLAGS = flags.FLAGS
flags.DEFINE_string("policy", None, "a run folder of an adaptive policy (policy.chunk_sizes set)", required=True)
flags.DEFINE_string("decoder", "adaptive", "decoder whose chunk sizes are recorded (adaptive or frozenK)")
flags.DEFINE_integer("episodes", 100, "episodes rolled out")
flags.DEFINE_integer("seed", 100_000, "first episode seed (default: disjoint from the demos')")
flags.DEFINE_integer("max_steps", 0, "steps per episode (0: the task's episode_length)")
flags.DEFINE_string("out", None, "output folder", required=True)


def staged(reward) -> bool:
    """Whether a reward takes whole-number stages (ALOHA's 0..4) rather than a continuous value
    (Push-T's coverage), judged from the rewards themselves so that no task is named."""
    import numpy as np

    return bool(np.all(reward == np.round(reward)))


def by_stage(chunk_size, reward, success_step, sizes) -> dict:
    """chunk_size, reward [E, T]; success_step [E] (T when never) -> {stage: {"steps", K: fraction}};
    a staged reward is its own stage, a continuous one is binned by tenths (0.8 = [0.8, 0.9))."""
    import numpy as np

    e, t = chunk_size.shape
    live = np.arange(t)[None, :] < success_step[:, None]
    stage = np.round(reward) if staged(reward) else np.floor(reward * 10) / 10
    out = {}
    for s in np.unique(stage[live]):
        k = chunk_size[live & (stage == s)]
        out[f"{s:g}"] = {"steps": int(k.size), **{str(size): round(float(np.mean(k == size)), 4) for size in sizes}}
    return out


def main(argv):
    del argv
    import jax
    import numpy as np

    from aloha_jax import decoding, io, rollout, runs
    from aloha_jax.evaluate import episode_keys

    try:
        config, env, policy, params, step = runs.load(FLAGS.policy, runs.read_config(FLAGS.policy).eval.weights)
        sizes = tuple(config.policy.get("chunk_sizes", None) or ())
        if not sizes:
            raise ValueError(f"the policy in {FLAGS.policy} has no chunk-size head (policy.chunk_sizes is empty)")
        dec = decoding.make(FLAGS.decoder, policy)
        if not isinstance(dec, (decoding.Gate, decoding.OpenLoop)):  # the decoders whose state keeps K
            raise ValueError(f"--decoder={FLAGS.decoder} keeps no chunk size; use adaptive or frozenK")
        if FLAGS.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {FLAGS.episodes}")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    commit = io.git_commit()  # before the rollouts: the code that runs them, not HEAD at the end
    steps = FLAGS.max_steps or int(env.config.episode_length)
    run = jax.jit(rollout.make_rollout(env, policy, dec, steps, record=True))
    res = jax.device_get(run(params, episode_keys(FLAGS.seed, FLAGS.episodes)))
    k, reward = np.asarray(res["chunk_size"]), np.asarray(res["reward"])
    success = np.asarray(res["success"]) > 0.5
    rep = int(np.argmax(success)) if success.any() else 0
    stages = by_stage(k, reward, np.asarray(res["steps_to_success"]), sizes)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    end = int(res["steps_to_success"][rep])
    fig, ax = plt.subplots(figsize=(8, 3.2))
    ax.step(np.arange(end), k[rep, :end], where="post", label="K_t (executed open loop)")
    ax.set_xlabel("control step")
    ax.set_ylabel("chunk size K_t")
    ax.set_yticks(sizes)
    ax2 = ax.twinx()
    ax2.plot(np.arange(end), reward[rep, :end], color="tab:orange", alpha=0.7, label="reward")
    ax2.set_ylabel("reward (stage)" if staged(reward) else "reward")
    ax.set_title(f"{config.env}: episode {rep} ({'solved' if success[rep] else 'not solved'}), {FLAGS.decoder}")
    fig.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    os.makedirs(FLAGS.out, exist_ok=True)
    with io.atomic_path(os.path.join(FLAGS.out, "chunk_sizes.png")) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    io.write_json(os.path.join(FLAGS.out, "chunk_sizes.json"), {
        "config": {"policy": FLAGS.policy, "policy_step": int(step), "env": config.env, "decoder": FLAGS.decoder,
                   "episodes": FLAGS.episodes, "seed": FLAGS.seed, "max_steps": steps, "sizes": list(sizes)},
        "git_commit": commit, "success_rate": float(success.mean()),
        "representative": {"episode": rep, "success": bool(success[rep]), "chunk_size": k[rep, :end].tolist(),
                           "reward": reward[rep, :end].round(4).tolist()},
        "by_stage": stages})
    print(f"{config.env}: {success.sum()}/{FLAGS.episodes} solved; representative episode {rep}")
    for s, d in stages.items():
        print(f"  stage {s}: {d['steps']} steps, " + ", ".join(f"K={size}: {d[str(size)]:.2f}" for size in sizes))
    return 0


if __name__ == "__main__":
    app.run(main)
