"""Speed of the hand network's training data (not a test): seconds per batch of the EgoHands training loader, with
our IoU crop and with torchvision's, from the same seed, and whether the two gave the same batches.

    .venv/bin/python benchmarks/bench_data.py                   # default scale, 25 batches each
    .venv/bin/python benchmarks/bench_data.py --batches 50 --scale tiny

The loader is the one ``+experiment=hand_net`` trains with (``conf/``: the scale's synthetic EgoHands-like set and
robot-camera frames, generated first if missing; SSD augmentation, ``num_workers`` 0, batch ``scale.batch_size``).
Only the crop's sampler differs: ``ego_lightning.data.transforms.IoUCrop`` against ``torchvision.transforms.v2.
RandomIoUCrop`` with the same arguments. Each is timed over ``--batches`` batches after ``torch.manual_seed(0)``,
with ``--threads`` torch threads, one after the other in this process.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def loader(scale: str):
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from ego_lightning.config import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", overrides=["+experiment=hand_net", f"scale={scale}"])
    dm = instantiate(cfg.data)
    dm.prepare_data()
    dm.setup("fit")
    return dm


def timed(dm, crop, batches: int) -> tuple[float, list]:
    """(seconds per batch, the batches) of the training loader with ``crop`` as the transform's IoU crop."""
    dl = dm.train_dataloader()
    dl.dataset.transform.crop = crop
    torch.manual_seed(0)
    out, t0 = [], time.perf_counter()
    for i, batch in enumerate(dl):
        out.append(batch)
        if i + 1 == batches:
            break
    return (time.perf_counter() - t0) / len(out), out


def same(a: list, b: list) -> bool:
    return len(a) == len(b) and all(
        torch.equal(x1, x2) and all(torch.equal(u["boxes"], v["boxes"]) and torch.equal(u["labels"], v["labels"])
                                    for u, v in zip(t1, t2))
        for (x1, t1), (x2, t2) in zip(a, b))


def main(argv=None) -> None:
    from torchvision.transforms import v2

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", default="default")
    ap.add_argument("--batches", type=int, default=25)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    dm = loader(a.scale)
    ours = dm.train_dataloader().dataset.transform.crop
    theirs = v2.RandomIoUCrop(min_scale=ours.min_scale, max_scale=ours.max_scale,
                              min_aspect_ratio=ours.min_aspect_ratio, max_aspect_ratio=ours.max_aspect_ratio)
    t_theirs, b_theirs = timed(dm, theirs, a.batches)
    t_ours, b_ours = timed(dm, ours, a.batches)
    bs = b_ours[0][0].shape[0]
    print(f"hand-network training data, scale {a.scale}, batch {bs}, {len(b_ours)} batches, threads "
          f"{torch.get_num_threads()}, num_workers 0 | torchvision RandomIoUCrop {t_theirs:.3f} s/batch | "
          f"IoUCrop {t_ours:.3f} s/batch ({t_theirs / t_ours:.1f}x) | same batches: {same(b_ours, b_theirs)}",
          flush=True)


if __name__ == "__main__":
    main()
