"""A future head for an already trained r: train a copy of h, with r frozen, to read r's maps, and write the
regressor checkpoint again with it (``model.future_head`` trains one beside r instead; docs/figures.md, "A head for
r's maps").

    python scripts/future_head_posthoc.py <regressor .ckpt> [--out <.ckpt>] [--epochs 3] [--lr 3e-4]

With ``--epochs 0`` it trains nothing and scores the checkpoint's own future head against h (a run of
``model.future_head=true``, or one this script wrote).

No labels: the head learns what the frozen h says on the true future map F_{t+Δ} from r's F̂ (KL on the classes,
smooth L1 on the boxes, :meth:`FutureHandPredictor.future_head_loss`), on the run's own training windows (its
config's feature cache). The head's score threshold is chosen on the run's validation clips, and both readers,
h and the future head, are scored on its test clips, each at its own threshold. The written checkpoint is the input
one with the head's weights, ``hyper_parameters.future_head`` and that threshold: ``rollout perception_ckpt=`` and
``eval`` read it as they read one trained with ``model.future_head=true``.
"""

from __future__ import annotations

import argparse
import math
import time

import torch
from hydra.utils import instantiate

from ego_lightning.checkpoints import read, regressor_from
from ego_lightning.evaluation.metrics import (
    FrameRecord,
    apply_threshold,
    choose_score_threshold,
    evaluate,
    one_box_per_class,
)
from ego_lightning.models.future import make_future_head
from ego_lightning.utils.io import atomic_path


def records(pred, loader, future: bool) -> list[FrameRecord]:
    out = []
    with torch.no_grad():
        for b in loader:
            sizes = [(int(w), int(h)) for w, h in b["image_size"]]
            for i, d in enumerate(pred.detect(pred.regress(b["inputs"].float()), sizes, future=future)):
                top = one_box_per_class(d["boxes"], d["scores"], d["labels"], -math.inf)
                out.append(FrameRecord(b["clip_id"][i], int(b["frame"][i]), int(b["target_frame"][i]), sizes[i], top,
                                       list(b["gt"][i])))
    return out


def train_head(pred, loader, epochs: int, lr: float) -> None:
    """``epochs`` passes over ``loader``'s windows training ``pred.future_head`` on r's maps (r frozen)."""
    opt = torch.optim.AdamW([p for p in pred.future_head.parameters() if p.requires_grad], lr=lr, weight_decay=1e-4)
    t0 = time.time()
    for epoch in range(epochs):
        total = n = 0
        for b in loader:
            with torch.no_grad():
                fhat = pred.regress(b["inputs"].float())
            loss = pred.future_head_loss(fhat, b["target"].float())
            opt.zero_grad()
            loss.backward()
            opt.step()
            total, n = total + float(loss.detach()), n + 1
        print(f"epoch {epoch}: future-head loss {total / n:.3f} ({time.time() - t0:.0f} s)", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("ckpt")
    ap.add_argument("--out", help="write the regressor checkpoint with the trained head here")
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--lr", type=float, default=3e-4)
    args = ap.parse_args()
    torch.manual_seed(0)
    pred = regressor_from(read(args.ckpt, expect_stage="regressor"))
    raw = torch.load(args.ckpt, map_location="cpu", weights_only=False)
    dm = instantiate(raw["ego_lightning"]["run_config"]["data"])
    dm.setup("fit")
    if args.epochs <= 0:
        if pred.future_head is None:
            raise SystemExit(f"{args.ckpt} has no future head: train one (--epochs N)")
        args.out = None
    else:
        pred.future_head = make_future_head(pred.hand_net)
        train_head(pred, dm.train_dataloader(), args.epochs, args.lr)
    pred.eval()
    report = {}
    for name, future in (("h", False), ("future_head", True)):
        thr = choose_score_threshold(records(pred, dm.val_dataloader(), future))
        m = evaluate(apply_threshold(records(pred, dm.test_dataloader(), future), thr))["metrics"]
        report[name] = {"threshold": thr, **{k: round(m[k]["mean"], 2) for k in
                                             ("f_measure", "dist_all", "dist_right", "precision", "recall")}}
        print(f"r's maps read by {name}: {report[name]}", flush=True)
    if not args.out:
        return
    thr = report["future_head"]["threshold"]
    raw["state_dict"].update({f"predictor.future_head.{k}": v for k, v in pred.future_head.state_dict().items()})
    raw["state_dict"]["score_threshold"] = torch.tensor(float(thr))
    raw["hyper_parameters"]["future_head"] = True
    raw["ego_lightning"]["score_threshold"] = float(thr)
    raw["ego_lightning"]["future_head_posthoc"] = {"from": str(args.ckpt), "epochs": args.epochs, "lr": args.lr,
                                                   "report": report}
    with atomic_path(args.out) as tmp:
        torch.save(raw, tmp)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
