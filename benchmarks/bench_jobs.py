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
sys.path[:0] = [str(ROOT), str(Path(__file__).resolve().parent)]


def images_per_s(preset: str, threads: int, iters: int, batch: int, start=None) -> float:
    import torch
    from bench_hand_net import DEFAULT_SIZES, build, joint_step

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    step = joint_step(build(preset, DEFAULT_SIZES[preset]).train(), batch)
    step()
    if start is not None:  # the processes time the same stretch
        start.wait()
    t0 = time.perf_counter()
    for _ in range(iters):
        step()
    return batch * iters / (time.perf_counter() - t0)


def _job(args, start, out) -> None:
    out.put(images_per_s(*args, start=start))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=["cpu", "paper"], default="cpu")
    ap.add_argument("--threads", type=int, default=2, help="cores to use (one process of N threads, N of one)")
    ap.add_argument("--iters", type=int, default=8)
    ap.add_argument("--batch", type=int, default=16)
    a = ap.parse_args(argv)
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
