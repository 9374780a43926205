"""Why ``tables`` trains two runs at once (``jobs=2``), measured (not a test): the hand network's joint training
step (multibox + reconstruction loss, backward, AdamW; random images with two boxes, no data loading) as images/s

- of one process at 1 and at ``--threads`` threads;
- of ``--threads`` processes of one thread each, started together (spawned), summed.

    .venv/bin/python benchmarks/bench_jobs.py [--preset cpu] [--threads 2] [--iters 8]

Run it on an otherwise idle machine: other load takes cores from the processes.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def images_per_s(preset: str, threads: int, iters: int, batch: int, start=None) -> float:
    import torch
    from bench_hand_net import DEFAULT_SIZES, build

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    w, h = DEFAULT_SIZES[preset]
    net = build(preset, (w, h)).train()
    x = torch.rand(batch, 3, h, w)
    box = torch.tensor([[0.1 * w, 0.55 * h, 0.3 * w, 0.95 * h], [0.6 * w, 0.5 * h, 0.85 * w, 0.9 * h]])
    targets = [{"boxes": box, "labels": torch.tensor([1, 2])} for _ in range(batch)]
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4)

    def step():
        loss = sum(net.loss(x, targets).values()) + net.reconstruction_loss(x)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    step()
    if start is not None:  # the processes time the same stretch
        start.wait()
    t0 = time.perf_counter()
    for _ in range(iters):
        step()
    return batch * iters / (time.perf_counter() - t0)


def _job(args, start, out) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    out.put(images_per_s(*args, start=start))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=["cpu", "paper"], default="cpu")
    ap.add_argument("--threads", type=int, default=2, help="cores to use (one process of N threads, N of one)")
    ap.add_argument("--iters", type=int, default=8)
    ap.add_argument("--batch", type=int, default=16)
    a = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    one = images_per_s(a.preset, 1, a.iters, a.batch)
    many = images_per_s(a.preset, a.threads, a.iters, a.batch)
    ctx = multiprocessing.get_context("spawn")
    start, out = ctx.Barrier(a.threads), ctx.Queue()
    procs = [ctx.Process(target=_job, args=((a.preset, 1, a.iters, a.batch), start, out)) for _ in range(a.threads)]
    for p in procs:
        p.start()
    jobs = [out.get() for _ in procs]
    for p in procs:
        p.join()
    print(f"hand network ({a.preset} preset, batch {a.batch}, joint step, {a.iters} steps after one warm-up):")
    print(f"  1 process, 1 thread:            {one:6.1f} img/s")
    print(f"  1 process, {a.threads} threads:           {many:6.1f} img/s ({many / one:.2f}x)")
    print(f"  {a.threads} processes, 1 thread each:   {sum(jobs):6.1f} img/s ({sum(jobs) / one:.2f}x; "
          f"each {', '.join(f'{j:.1f}' for j in jobs)})")


if __name__ == "__main__":
    main()
