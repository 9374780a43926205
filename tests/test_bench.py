"""The benchmark report and the GPU bench script run as a user runs them (at tiny sizes: speed is not tested)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from _pipeline import ROOT

REPORT_KEYS = ("machine", "sgemm", "networks", "streaming", "ring_buffer", "k_latency", "training", "world",
               "simulator")


def test_the_bench_report_writes_every_figure_with_how_it_was_measured(tmp_path):
    """`make bench`'s script at tiny scale: both files, every section, each row saying how it was measured."""
    import runpy

    out = tmp_path / "bench"
    report = runpy.run_path(str(ROOT / "benchmarks" / "report.py"))  # in this process: torch is imported already
    report["main"](["--scale", "tiny", "--reps", "1", "--frames", "12", "--sim-steps", "30", "--skip-paper",
                    "--out", str(out)])
    rep = json.loads((out / "bench.json").read_text())
    assert set(REPORT_KEYS) <= set(rep)
    assert {"cpu", "cores", "torch", "onnxruntime", "threads"} <= set(rep["machine"])
    rows = {(s["preset"], s["k"], s["backend"]): s for s in rep["streaming"]}
    # the paper preset's rows come from the same functions (skipped here: ~1 min of VGG at 640x360 on 2 cores)
    want = {("cpu", k, b) for k in (1, 5, 10) for b in ("torch", "onnx")}
    assert set(rows) == want
    assert all(s["p50_ms"] > 0 and s["p95_ms"] >= s["p50_ms"] and s["networks_p50_ms"] > 0 and s["how"]
               for s in rows.values())
    assert len({s["threads"] for s in rows.values()}) == 1  # eager and ONNX Runtime at the same thread count
    for part in ("g", "r", "h_head"):
        n = rep["networks"]["cpu K=10"][part]
        assert n["gflop"] > 0 and n["gflops"] > 0
        # each share against both GEMMs of the same run: torch.matmul's and oneDNN's (the convs' library)
        assert n["share_of_sgemm"] == pytest.approx(n["gflops"] / rep["sgemm"]["gflops"])
        assert n["share_of_onednn_gemm"] == pytest.approx(n["gflops"] / rep["sgemm"]["onednn_gflops"])
        # the matmul ceiling times the same arithmetic as FlopCounterMode counts, as one GEMM per conv
        assert n["matmul_ceiling"]["gflop"] == pytest.approx(n["gflop"], rel=0.01) and n["matmul_ceiling"]["ms"] > 0
    kl = rep["k_latency"]  # every K's step timed in turn, each against K=1's
    assert set(kl["p50_ms"]) == {"K=1", "K=5", "K=10"} and kl["ratio_to_k1"]["K=1"] == 1.0
    assert all(v > 0 for v in kl["p50_ms"].values())
    onnx = rep["networks"]["cpu K=10"]["onnx"]
    for part in ("g", "r", "rh", "h_head"):  # ONNX Runtime's parts, r alone among them, each against the sgemm
        assert onnx[part]["ms"] > 0 and onnx[part]["share_of_sgemm"] > 0 and onnx[part]["share_of_onednn_gemm"] > 0
    assert onnx["r"]["gflop"] == pytest.approx(rep["networks"]["cpu K=10"]["r"]["gflop"])
    assert {"hand_net", "regressor_k1", "regressor_k5", "regressor_k10", "manipulation"} <= set(rep["training"])
    assert rep["simulator"]["closed_loop_steps_per_s"] > 0 and rep["simulator"]["closed_loop_onnx_steps_per_s"] > 0
    assert rep["world"]["frames_per_s"] > 0
    md = (out / "bench.md").read_text()
    assert "Streaming prediction" in md and "sgemm" in md and "| cpu | 10 | onnx |" in md


def test_the_gpu_bench_needs_only_torch_torchvision_and_the_models(tmp_path):
    """scripts/gpu_bench.sh's Python half, on the CPU here, with hydra, omegaconf, pybullet, lightning and PyYAML
    blocked: the networks are still built from the presets' files."""
    script = (
        "import importlib.abc, runpy, sys\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('hydra', 'omegaconf', 'pybullet', 'lightning', 'yaml'):\n"
        "            raise ImportError('blocked: ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        f"sys.argv = ['gpu_bench.py', '--preset', 'cpu', '--device', 'cpu', '--reps', '2', '--json', "
        f"{str(tmp_path / 'gpu.json')!r}]\n"
        "runpy.run_path('benchmarks/gpu_bench.py', run_name='__main__')\n"
    )
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    (row,) = json.loads((tmp_path / "gpu.json").read_text())
    assert row["preset"] == "cpu" and row["size"] == [256, 144] and row["p50_ms"] > 0
