"""What Push-T demonstration sets look like (`aloha_jax.data.demo_stats.pusht`: episode length,
pauses, path, pushes, contact and orbit-direction entropy), one row per folder, beside Diffusion
Policy's human set.

    python -m experiments.demo_stats --demos=DEMOS_A,DEMOS_B --max_episodes=200 --out=stats.json

Reads each folder's demos.npz (written by generate_demos or import_lerobot); writes --out (JSON,
{folder: statistics, with demos.npz's digest (`demos.digest`, as training records it) and the
device the set was made on}) atomically when given, and prints the table.
"""

from __future__ import annotations

from absl import flags

from experiments import cli

FLAGS = flags.FLAGS
flags.DEFINE_list("demos", None, "Push-T demonstration folders", required=True)
flags.DEFINE_integer("max_episodes", 0, "the first N episodes of each (0: all), as training's max_episodes takes them",
                     lower_bound=0)
flags.DEFINE_string("out", None, "JSON file to write (absent: print only)")


def main(argv):
    del argv
    from aloha_jax.data import demo_stats, demos
    from aloha_jax.utils import io

    rows = {}
    for folder in FLAGS.demos:
        meta = demos.load_meta(folder)
        env = meta.get("env", "pusht")
        if env != "pusht":
            raise ValueError(f"--demos: {folder} holds {env} episodes; the statistics are Push-T's")
        rows[folder] = demo_stats.pusht(demos.first_episodes(demos.load(folder), FLAGS.max_episodes))
        rows[folder].update(sha256=demos.digest(folder), card=meta.get("card"))
    if FLAGS.out:
        io.write_result(FLAGS.out, {"max_episodes": FLAGS.max_episodes, "sets": rows})
    print("| demos | episodes | length mean +- sd | pauses | path px | pushes | contact bits | orbit-direction bits |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for folder, s in rows.items():
        print(f"| {folder} | {s['episodes']} | {s['length_mean']:.1f} +- {s['length_std']:.1f} | {s['pause_fraction']:.3f} "
              f"| {s['path_length_mean']:.0f} | {s['pushes_per_episode']:.1f} | {s['contact_entropy_bits']:.2f} "
              f"| {s['orbit_direction_entropy_bits']:.2f} |")
    human = demo_stats.HUMAN_SET
    print(f"| Diffusion Policy's human set | {human['episodes']} | {human['length_mean']:.1f} | | | | | |")
    return 0


if __name__ == "__main__":
    cli.run(main)
