"""benchmarks.trace_summary on a hand-made GPU trace: busy time is the union of kernel intervals
(overlapping streams count once), idle is the rest of the span, kernels are classified by name."""

import gzip
import json

import pytest

from benchmarks import trace_summary


def _trace():
    meta = [{"ph": "M", "pid": 1, "name": "process_name", "args": {"name": "/host:CPU"}},
            {"ph": "M", "pid": 7, "name": "process_name", "args": {"name": "/device:GPU:0"}}]
    kernel = lambda name, ts, dur, tid=1: {"ph": "X", "pid": 7, "tid": tid, "name": name, "ts": ts, "dur": dur}
    return meta + [
        kernel("sm90_xmma_fprop_implicit_gemm_bf16", 0, 40),
        kernel("cutlass_80_tensorop_s1688gemm", 30, 20, tid=2),  # overlaps the convolution by 10
        kernel("loop_add_fusion", 70, 10),
        kernel("input_reduce_fusion", 90, 10),
        kernel("transpose_copy_fusion", 100, 5),
        kernel("nvjet_sm90_tst_256x128_64x4_2x4_h_bz_coopA_TNT", 105, 4),  # cuBLAS's Hopper GEMM
        kernel("void potrf_cta_lower_batch<float, float, 16>(int, int, int, float**)", 109, 3),
        kernel("_build_megakernel__locals___render_megakernel_77431168_cuda_kernel_forward", 112, 8),
        {"ph": "X", "pid": 1, "tid": 3, "name": "PjitFunction(f)", "ts": 0, "dur": 500},  # host: not counted
    ]


def test_summary_of_a_gpu_trace(tmp_path):
    folder = tmp_path / "plugins" / "profile" / "run"
    folder.mkdir(parents=True)
    with gzip.open(folder / "host.trace.json.gz", "wt") as f:
        json.dump({"traceEvents": _trace()}, f)
    s = trace_summary.summarize(trace_summary.load(str(tmp_path)))
    gpu = s["/device:GPU:0"]
    assert list(s) == ["/device:GPU:0"]
    assert gpu["span_us"] == 120 and gpu["busy_us"] == 50 + 10 + 10 + 5 + 4 + 3 + 8
    assert gpu["idle"] == pytest.approx(1 - 90 / 120)
    assert gpu["kinds"] == {"convolution": 40, "matmul": 24, "other fusion": 10, "reduction": 10, "copy / transpose": 5,
                            "render": 8, "linear solve": 3}
    assert gpu["kernels"][0] == ("sm90_xmma_fprop_implicit_gemm_bf16", 40, 1)
    assert "| convolution | 0.04 | 40.0% |" in trace_summary.report(s)


def test_a_trace_without_device_kernels_is_refused(tmp_path):
    with gzip.open(tmp_path / "h.trace.json.gz", "wt") as f:
        json.dump({"traceEvents": _trace()[:1]}, f)
    with pytest.raises(ValueError, match="no device kernels"):
        trace_summary.summarize(trace_summary.load(str(tmp_path)))
    with pytest.raises(ValueError, match="no \\*.trace.json.gz"):
        trace_summary.load(str(tmp_path / "empty"))
