"""Speed of the hand network f = h∘g (not a test): training images/s, and batch-1 latency of g and of h.

    .venv/bin/python benchmarks/bench_hand_net.py                       # both presets, default sizes
    .venv/bin/python benchmarks/bench_hand_net.py --preset cpu --threads 2 --iters 20
    .venv/bin/python benchmarks/bench_hand_net.py --preset paper --size 1280 720 --device cuda

Presets are the Hydra config groups ``model/backbone`` + ``model/autoencoder`` (``cpu``, ``paper``) composed from
``conf/``; default input sizes (W, H): ``cpu`` 256×144 (the default scale), ``paper`` 640×360 (the authors'
later 16:9 input, F = 256×23×40 ≈ their 256×25×25). Training is measured on random images with two
hand-sized boxes each (the loss, backward and an AdamW step; no data loading); latency is the median over
``--iters`` runs after one warm-up, in eval mode under ``torch.no_grad``. Prints one line per preset.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT_SIZES = {"cpu": (256, 144), "paper": (640, 360)}
DEFAULT_BATCH = {"cpu": 16, "paper": 4}


def build(preset: str, size: tuple[int, int]):
    from hydra import compose, initialize_config_dir

    from ego_lightning.models.hand_net import HandNet

    with initialize_config_dir(config_dir=str(ROOT / "conf" / "model"), version_base="1.3"):
        cfg = compose("hand_net", overrides=[f"backbone={preset}", f"autoencoder={preset}", "image_size=[1,1]"])
    from omegaconf import OmegaConf

    c = OmegaConf.to_container(cfg, resolve=False)
    return HandNet.from_config(c["backbone"], c["autoencoder"], c["detector"], size)


def joint_step(net, batch: int):
    """One joint training step of ``net`` (multibox + reconstruction loss, backward, AdamW) on random images of its
    size with two hand-sized boxes each, as a callable: what `report.py` and `bench_jobs.py` time."""
    w, h = net.image_size
    x = torch.rand(batch, 3, h, w)
    box = torch.tensor([[0.1 * w, 0.55 * h, 0.3 * w, 0.95 * h], [0.6 * w, 0.5 * h, 0.85 * w, 0.9 * h]])
    targets = [{"boxes": box, "labels": torch.tensor([1, 2])} for _ in range(batch)]
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4)

    def step():
        loss = sum(net.loss(x, targets).values()) + net.reconstruction_loss(x)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return step


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def _median_s(fn, iters: int, device: torch.device) -> float:
    fn()
    _sync(device)
    times = []
    for _ in range(iters):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench(preset: str, size: tuple[int, int], batch: int, iters: int, device: torch.device) -> dict:
    w, h = size
    net = build(preset, size).to(device)
    n_params = sum(p.numel() for p in net.parameters())
    x = torch.rand(batch, 3, h, w, device=device)
    box = torch.tensor([[0.1 * w, 0.55 * h, 0.3 * w, 0.95 * h], [0.6 * w, 0.5 * h, 0.85 * w, 0.9 * h]], device=device)
    targets = [{"boxes": box, "labels": torch.tensor([1, 2], device=device)} for _ in range(batch)]
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4)

    def train_step():
        losses = net.loss(x, targets)
        loss = losses["bbox_regression"] + losses["classification"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    net.train()
    step_s = _median_s(train_step, iters, device)
    net.eval()
    x1 = x[:1]
    with torch.no_grad():
        f = net.g(x1)
        g_s = _median_s(lambda: net.g(x1), iters, device)
        h_s = _median_s(lambda: net.h(f), iters, device)
    return {
        "preset": preset, "size": f"{w}x{h}", "device": str(device), "threads": torch.get_num_threads(),
        "params_M": n_params / 1e6, "F": "x".join(str(v) for v in f.shape[1:]), "priors": net.num_default_boxes(),
        "train_img_s": batch / step_s, "batch": batch, "g_ms": 1000 * g_s, "h_ms": 1000 * h_s,
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=["cpu", "paper", "both"], default="both")
    ap.add_argument("--size", type=int, nargs=2, metavar=("W", "H"), help="input size (default: per preset)")
    ap.add_argument("--batch", type=int, help="training batch (default: cpu 16, paper 4)")
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    device = torch.device(a.device)
    for preset in (["cpu", "paper"] if a.preset == "both" else [a.preset]):
        size = tuple(a.size) if a.size else DEFAULT_SIZES[preset]
        r = bench(preset, size, a.batch or DEFAULT_BATCH[preset], a.iters, device)
        print(
            f"{r['preset']:5s} {r['size']:>9s} {r['device']} threads={r['threads']} params={r['params_M']:.2f}M "
            f"F={r['F']} priors={r['priors']} | train {r['train_img_s']:.1f} img/s (batch {r['batch']}) | "
            f"g {r['g_ms']:.1f} ms | h {r['h_ms']:.1f} ms (batch 1)",
            flush=True,
        )


if __name__ == "__main__":
    main()
