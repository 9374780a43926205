"""Eager g and r against their frozen, inference-optimised TorchScript traces (``torch.jit.freeze`` +
``torch.jit.optimize_for_inference``: BatchNorm folded, oneDNN convolutions), batch 1, the cpu preset at the
scale's size, each as a share of a 2048² sgemm timed in the same process (issue 13's arithmetic-rate target).

    python benchmarks/bench_jit.py [--scale default] [--threads 2] [--reps 30]
"""

from __future__ import annotations

import argparse
import warnings

import torch
from report import _flops, build_predictor, median_ms, sgemm  # benchmarks/report.py, beside this script


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", default="default")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=30)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    from ego_lightning.export import _G

    pred = build_predictor("cpu", a.scale, 10)[0].eval()
    w, h = pred.image_size
    x = torch.rand(1, 3, h, w)
    gemm = sgemm(5)["gflops"]
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the tracer's shape checks, traced as constants
        f = pred.features(x)
        win = f.unsqueeze(1).expand(1, pred.k, *f.shape[1:]).contiguous()
        opt = lambda m, ex: torch.jit.optimize_for_inference(torch.jit.freeze(torch.jit.trace(m.eval(), (ex,))))
        g_jit, r_jit = opt(_G(pred), x), opt(pred.regressor, win)
        rows = [("g", lambda: pred.features(x), lambda: g_jit(x), _flops(lambda: pred.features(x))),
                ("r", lambda: pred.regress(win), lambda: r_jit(win), _flops(lambda: pred.regress(win)))]
        print(f"sgemm {gemm:.1f} GFLOP/s, {a.threads} threads, median of {a.reps} after 5 warm-ups")
        for name, eager, jit, flops in rows:
            for how, fn in (("eager", eager), ("jit-optimised", jit)):
                ms = median_ms(fn, a.reps, 5)
                rate = flops / 1e9 / (ms / 1000)
                print(f"{name} {how:14s} {ms:6.2f} ms  {rate:6.1f} GFLOP/s  {100 * rate / gemm:3.0f} % of sgemm")
        print(f"largest difference, jit against eager: g {(g_jit(x) - pred.features(x)).abs().max().item():.1e}, "
              f"r {(r_jit(win) - pred.regress(win)).abs().max().item():.1e}")


if __name__ == "__main__":
    main()
