"""What every benchmark's JSON rows share: rows merged by key into one file, so that rows of several
cards (`io.card()`, which each row names) or runs live side by side."""

from __future__ import annotations

import os


def merge_rows(path: str, rows: list[dict], key: tuple) -> None:
    """path's {"rows": [...]} with `rows` replacing those of the same `key` values, atomically.
    A row written before a key field existed has it as None."""
    from aloha_jax.utils import io

    old = io.read_json(path)["rows"] if os.path.exists(path) else []
    new_keys = {tuple(r.get(k) for k in key) for r in rows}
    kept = [r for r in old if tuple(r.get(k) for k in key) not in new_keys]
    io.write_result(path, {"rows": kept + rows})


def device_counts(values: list[str]) -> list[int]:
    """A --devices flag's values as device counts, each between 1 and the devices there are
    (empty: all of them); a bad one raises app.UsageError."""
    import jax
    from absl import app

    there = len(jax.devices())
    try:
        counts = [int(x) for x in values] or [there]
    except ValueError:
        raise app.UsageError(f"--devices must be device counts, got {values}") from None
    bad = [k for k in counts if not 1 <= k <= there]
    if bad:
        raise app.UsageError(f"--devices: {bad} out of range; this machine has {there} devices")
    return counts


def traced(call, trace_dir: str, what: str) -> None:
    """Runs `call()` (a jitted call, compiled already) under `jax.profiler.trace` into `trace_dir`
    and prints where its device time went (`benchmarks.trace_summary`), or why it cannot say."""
    import jax

    from benchmarks import trace_summary

    with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
        jax.block_until_ready(call())
    print(f"\n# trace of one {what}: {trace_dir}")
    try:
        print(trace_summary.report(trace_summary.summarize(trace_summary.load(trace_dir))), flush=True)
    except ValueError as e:
        print(f"# {e}", flush=True)
