"""What every script shares: the process setup before JAX runs, and bad input as a one-line error.

    if __name__ == "__main__":
        cli.run(main)

`run` sets the XLA flags this jaxlib needs (`aloha_jax.utils.xla`), quiets JAX's probing of
backends that are not there, keeps the libraries' warnings, and turns a ValueError or OSError out of `main`
(a bad flag value, a missing or corrupt file) into `error: <message>` on one line and exit
status 2; `--traceback` shows the whole traceback instead. Outputs are written atomically, so a
failed run leaves nothing half-written. A script whose `--workdir` or `--out` lies in the
repository's `results/` or `benchmarks/results/` refuses to start from a tree with uncommitted
changes unless `--allow_dirty` (`check_publishable`). A script that calls `distributed_flags()` at import runs
as one process of several (`--coordinator`, `--num_processes`, `--process_id`): `run` joins them
(`aloha_jax.utils.distributed.initialize`) before `main`.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import traceback

from absl import app, flags

flags.DEFINE_bool("traceback", False, "on an error, print the whole traceback instead of one line")
flags.DEFINE_bool("allow_dirty", False, "write into results/ or benchmarks/results/ from a tree with uncommitted "
                  "changes; the files then name the diff's hash in their commit")

QUIET = ("jax._src.xla_bridge",)  # JAX's probing of backends that are not there (TPU, CUDA on a CPU machine)


def command() -> str:
    """This process's command line as it is typed from the repository root, `python -m
    experiments.NAME ARGS...`, for the files a script writes: under `-m`, sys.argv[0] is the
    script's absolute path, which names the machine and not the command."""
    name = os.path.splitext(os.path.basename(sys.argv[0]))[0]
    return " ".join([f"python -m experiments.{name}", *sys.argv[1:]])


def distributed_flags() -> None:
    """Defines --coordinator, --num_processes and --process_id: the script runs as one process of
    a multi-process JAX run (every process computes; process 0 writes the files)."""
    flags.DEFINE_string("coordinator", "", "HOST:PORT of process 0, the same on every process of a multi-process run "
                        "(empty: one process)")
    flags.DEFINE_integer("num_processes", 1, "processes of the run, e.g. one per host", lower_bound=1)
    flags.DEFINE_integer("process_id", 0, "this process's index in [0, --num_processes); 0 writes the files",
                         lower_bound=0)


def run(main) -> None:
    """absl's app.run(main) with the process setup, one-line flag errors and `guard`."""
    setup()
    app.run(guard(main), flags_parser=parse_flags)


def setup() -> None:
    """Before the first JAX computation: the XLA flags this jaxlib needs, quiet library logs."""
    from aloha_jax.utils import xla

    xla.configure()
    for name in QUIET:
        logging.getLogger(name).setLevel(logging.ERROR)


def guard(main):
    """main(argv) -> its exit status, a ValueError or OSError out of it printed as one line
    (`error: ...`, status 2), or with `--traceback` as the whole traceback."""
    def guarded(argv):
        from absl import logging as absl_logging

        absl_logging.set_verbosity(absl_logging.WARNING)
        try:
            check_publishable()
            join_processes()
            return main(argv)
        except (ValueError, OSError) as e:
            if flags.FLAGS.traceback:
                traceback.print_exc()
            else:
                # A failed checkpoint read leaves orbax's other reads to fail as they are
                # collected, each printing a traceback that says nothing more.
                sys.unraisablehook = lambda unraisable: None
                print(f"error: {e}", file=sys.stderr)
            return 2

    return guarded


OUTPUT_FLAGS = ("workdir", "out")  # the flags that name where a script writes


def check_publishable(outputs: dict | None = None, allow_dirty: bool | None = None) -> None:
    """A script that writes into the repository's published folders (`io.PUBLISHED`) runs from a
    committed tree, so the files it writes name the code that made them; `--allow_dirty` lets it
    run anyway (the commit it records then carries the diff's hash). A ValueError otherwise.
    outputs: {flag name: value} (default: this script's OUTPUT_FLAGS); allow_dirty: default the flag."""
    from aloha_jax.utils import io

    f = flags.FLAGS
    outputs = {n: f[n].value for n in OUTPUT_FLAGS if n in f} if outputs is None else outputs
    allow_dirty = f.allow_dirty if allow_dirty is None else allow_dirty
    targets = [(n, v) for n, v in outputs.items() if v and io.published(v)]
    if not targets or allow_dirty or os.environ.get("ALOHA_JAX_GIT_COMMIT"):
        return
    try:
        changed = io.uncommitted()
    except (OSError, subprocess.SubprocessError):
        return  # no git checkout: the commit is recorded as 'unknown'
    if changed:
        name, value = targets[0]
        raise ValueError(f"--{name}={value}: the tree has uncommitted changes to tracked files; commit them before "
                         f"writing published results, or pass --allow_dirty (the files then name the diff's hash)")


def join_processes() -> None:
    """With `distributed_flags` defined: this process joins the others (a no-op for one), before
    the first JAX computation; a bad combination raises a one-line ValueError."""
    if "coordinator" not in flags.FLAGS:
        return
    from aloha_jax.utils import distributed

    f = flags.FLAGS
    given = f"--coordinator={f.coordinator} --num_processes={f.num_processes} --process_id={f.process_id}"
    try:
        distributed.initialize(f.coordinator, f.num_processes, f.process_id)
    except ValueError as e:
        raise ValueError(f"{given}: {e}") from None
    except RuntimeError as e:  # e.g. the coordinator never answered
        reason = (str(e).strip().splitlines() or [type(e).__name__])[0][:240]
        raise ValueError(f"{given}: cannot join the run: {reason}") from None


def define_config_dict(name: str, config, help_text: str) -> None:
    """`config_flags.DEFINE_config_dict`, with its error on one line: ml_collections reads the
    `--<name>.<entry>` overrides off sys.argv as it defines them, so an entry the config lacks
    fails here, before parsing, as a flag error (exit 1)."""
    from ml_collections import config_flags

    try:
        config_flags.DEFINE_config_dict(name, config, help_text, lock_config=True)
    except (AttributeError, KeyError) as e:
        _flag_error(_unknown_field(e, sys.argv[1:], name))


def _unknown_field(e: Exception, argv, name: str = "config") -> str:
    names = [a.split("=")[0] for a in argv if a.startswith(f"--{name}.")]
    return f"a config override names a field the config does not have ({e}); overrides given: {names}"


def _flag_error(message: str) -> None:
    print(f"FATAL Flags parsing error: {message}", file=sys.stderr)
    print("Pass --helpshort or --helpfull to see help on flags.", file=sys.stderr)
    sys.exit(1)


def parse_flags(argv):
    """absl's flag parsing, with its error on one line: a config file's error (ml_collections
    quotes the whole traceback of `get_config`) is cut to the flag and the exception."""
    try:
        return flags.FLAGS(argv)
    except flags.Error as e:
        lines = [line.strip() for line in str(e).splitlines() if line.strip()]
        message = lines[0] if "Traceback" not in str(e) else f"{lines[0]} {lines[-1]}"
    except (AttributeError, KeyError) as e:  # ml_collections' error for a --config.<field> it lacks
        if not any(a.startswith("--config.") for a in argv):
            raise
        message = _unknown_field(e, argv)
    _flag_error(message)


def recorded_rollout(env, policy, decoder, params, steps: int, episodes: int, seed: int, desc: str,
                     progress: bool) -> dict:
    """`episodes` episodes (seeds from `seed`) of `steps` steps in one compiled rollout with every
    step recorded (`aloha_jax.eval.make_rollout`, recorded), progress reported from inside it
    when `progress` -> its outputs on the host ([E] and [E, T, ...] arrays)."""
    import jax

    from aloha_jax.eval import RolloutSpec, episode_keys, make_rollout, progress_interval
    from aloha_jax.utils.progress import Progress

    with Progress(episodes * steps, desc, unit="ep-step", enabled=progress) as bar:
        hook = {"on_step": lambda t: bar.update_to(episodes * int(t)), "every": progress_interval(steps)}
        spec = RolloutSpec(num_steps=steps, record=True, **(hook if progress else {}))
        run = jax.jit(make_rollout(env, policy, decoder, spec))
        return jax.device_get(run(params, episode_keys(seed, episodes)))


def nonnegative_numbers(values) -> bool:
    """Validator of a list flag of numbers >= 0."""
    try:
        return all(float(v) >= 0 for v in values)
    except (TypeError, ValueError):
        return False


def env_overrides(env_name: str, text: str) -> dict:
    """'key=value;key=value' -> overrides of task `env_name`'s config, each cast to the type of
    its default; unknown keys or bad values raise a one-line ValueError."""
    import envs
    from aloha_jax.utils import overrides

    return overrides.parse(envs.get_default_config(env_name), text, env_name)


def expert_overrides(env_name: str, text: str) -> dict:
    """'key=value;key=value' -> overrides of the settings of `env_name`'s expert
    (`experts.tunables`), each cast to the type of its default; one-line ValueError otherwise."""
    from aloha_jax import experts
    from aloha_jax.utils import overrides

    if not text.strip():
        return {}
    return overrides.parse(experts.tunables(env_name), text, f"{env_name}'s expert")
