"""Where a traced program's device time goes: reads the Perfetto trace that `jax.profiler.trace(dir,
create_perfetto_trace=True)` writes and sums the device's kernels by kind and by name.

    python -m benchmarks.trace_summary --trace_dir=TRACE [--top=15]

Per device (a `/device:GPU:N` process of the trace; a CPU run's trace has no kernel events): the span from its first kernel's start to its last kernel's end, the busy time
(the union of its kernels' intervals, so overlapping streams count once), the idle share of the
span (launch gaps and host waits), and the kernels' time by kind (convolution, matmul, reduction,
copy / transpose, other fusions: a classification of kernel names, stated in `KINDS`) and by name.
"""

from __future__ import annotations

import glob
import gzip
import json
import os
import re
from collections import defaultdict

from absl import flags

FLAGS = flags.FLAGS
if __name__ == "__main__":
    flags.DEFINE_string("trace_dir", None, "the folder given to jax.profiler.trace", required=True)
    flags.DEFINE_integer("top", 15, "kernels listed by name", lower_bound=0)

# First match wins: MuJoCo Warp's ray tracer is one kernel named after its render megakernel;
# cuDNN / CUTLASS convolution kernels carry conv, fprop, dgrad or wgrad in their names; the
# batched Cholesky and triangular solves of MJX's constraint solver come from cuSOLVER / cuBLAS
# (potrf, trsm, syrk); GEMMs come from cuBLAS (gemm, gemv, cublas, and nvjet, its Hopper GEMM
# kernels), CUTLASS or Triton's matmul emitter; XLA names its own fusions after their root
# (reduce, copy, transpose, loop_*, input_*).
KINDS = (
    ("render", r"render_megakernel"),
    ("convolution", r"conv|fprop|dgrad|wgrad"),
    ("linear solve", r"potrf|trsm|syrk|getrf"),
    ("matmul", r"gemm|gemv|cublas|cutlass|matmul|dot|xmma|nvjet"),
    ("reduction", r"reduce|reduction"),
    ("copy / transpose", r"copy|transpose|memcpy|memset|concatenate|dynamic.update.slice|slice"),
    ("other fusion", r"."),
)


def kind_of(name: str) -> str:
    low = name.lower()
    return next(k for k, pattern in KINDS if re.search(pattern, low))


def trace_file(trace_dir: str) -> str:
    """The newest `*.trace.json.gz` under `trace_dir` (one per traced run); a one-line error if none."""
    files = glob.glob(os.path.join(trace_dir, "**", "*.trace.json.gz"), recursive=True)
    files = [f for f in files if not os.path.basename(f).startswith("perfetto")] or files
    if not files:
        raise ValueError(f"--trace_dir={trace_dir}: no *.trace.json.gz under it (was it written by "
                         "jax.profiler.trace(..., create_perfetto_trace=True)?)")
    return max(files, key=os.path.getmtime)


def _union(intervals: list[tuple[float, float]]) -> float:
    total, end = 0.0, float("-inf")
    for a, b in sorted(intervals):
        if b > end:
            total += b - max(a, end)
            end = b
    return total


def summarize(events: list[dict]) -> dict:
    """Trace events (Chrome trace format) -> {device name: {"span_us", "busy_us", "idle", "kinds":
    {kind: us}, "kernels": [(name, us, calls)] longest first}}."""
    procs = {e["pid"]: e["args"]["name"] for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
    devices = {pid: name for pid, name in procs.items() if name.startswith("/device:")}
    by_dev = defaultdict(list)
    for e in events:
        if e.get("ph") == "X" and e.get("dur", 0) > 0 and e.get("pid") in devices:
            by_dev[devices[e["pid"]]].append(e)
    if not by_dev:
        raise ValueError(f"the trace has no device kernels (processes: {sorted(procs.values())}); a CPU run's "
                         "trace records none")
    out = {}
    for dev, evs in by_dev.items():
        spans = [(e["ts"], e["ts"] + e["dur"]) for e in evs]
        span = max(b for _, b in spans) - min(a for a, _ in spans)
        busy = _union(spans)
        kinds, names = defaultdict(float), defaultdict(lambda: [0.0, 0])
        for e in evs:
            kinds[kind_of(e["name"])] += e["dur"]
            names[e["name"]][0] += e["dur"]
            names[e["name"]][1] += 1
        out[dev] = {"span_us": span, "busy_us": busy, "idle": 1 - busy / span if span else 0.0, "kinds": dict(kinds),
                    "kernels": sorted(((n, t, c) for n, (t, c) in names.items()), key=lambda x: -x[1])}
    return out


def load(trace_dir: str) -> list[dict]:
    with gzip.open(trace_file(trace_dir)) as f:
        data = json.load(f)
    return data["traceEvents"] if isinstance(data, dict) else data


def report(summary: dict, top: int = 15) -> str:
    """Markdown tables of `summarize`'s result."""
    lines = []
    for dev, s in summary.items():
        total = sum(s["kinds"].values())
        lines += [f"{dev}: span {s['span_us'] / 1e3:.2f} ms, busy {s['busy_us'] / 1e3:.2f} ms, "
                  f"idle {100 * s['idle']:.1f}% of the span", "", "| kind | ms | share of kernel time |", "|---|---:|---:|"]
        lines += [f"| {k} | {t / 1e3:.2f} | {100 * t / total:.1f}% |"
                  for k, t in sorted(s["kinds"].items(), key=lambda x: -x[1])]
        lines += ["", "| kernel | kind | calls | ms | share |", "|---|---|---:|---:|---:|"]
        lines += [f"| `{n[:90]}` | {kind_of(n)} | {c} | {t / 1e3:.2f} | {100 * t / total:.1f}% |"
                  for n, t, c in s["kernels"][:top]]
        lines.append("")
    return "\n".join(lines)


def main(argv):
    del argv
    print(report(summarize(load(FLAGS.trace_dir)), FLAGS.top))
    return 0


if __name__ == "__main__":
    from experiments import cli

    cli.run(main)
