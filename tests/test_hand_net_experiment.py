"""`+experiment=hand_net scale=tiny` end to end: train, test, results.json, checkpoint stage, resume."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from ego_lightning.classes import HAND_CLASSES
from ego_lightning.evaluation.metrics import METRIC_KEYS
from ego_lightning.utils.run import RESULT_KEYS

ROOT = Path(__file__).resolve().parents[1]


def _train(run_dir: Path, data_dir: Path, *overrides: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PROJECT_ROOT": str(ROOT)}
    cmd = [sys.executable, "-m", "ego_lightning.train", "+experiment=hand_net", "scale=tiny", "logger=tensorboard",
           f"paths.data_dir={data_dir}", f"paths.outputs_dir={run_dir.parent / 'outputs'}", f"hydra.run.dir={run_dir}",
           *overrides]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("hand_net")
    run_dir, data_dir = base / "run", base / "data"
    p = _train(run_dir, data_dir)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return run_dir, data_dir


def test_tiny_experiment_writes_results_with_every_key(tiny_run):
    run_dir, _ = tiny_run
    res = json.loads((run_dir / "results.json").read_text())
    assert set(RESULT_KEYS) <= set(res)
    assert res["stage"] == "hand_net" and res["experiment"] == "hand_net"
    for k in METRIC_KEYS:
        assert set(res["metrics"][k]) == {"mean", "std", "n"}, k
    assert res["metrics"]["f_measure"]["n"] == 8  # MainSplit: 8 test videos
    for hand in HAND_CLASSES:
        assert {"precision", "recall", "f_measure", "dist"} <= set(res["metrics_per_class"][hand])
    assert res["config"]["model"]["backbone"]["preset"] == "cpu"
    assert res["timing"]["wall_s"] > 0
    # TensorBoard got losses, metrics and prediction images
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = list(run_dir.rglob("events.out.tfevents.*"))
    assert events
    tags = {"scalars": set(), "images": set()}
    for e in events:
        acc = EventAccumulator(str(e), size_guidance={"images": 1})
        acc.Reload()
        tags["scalars"] |= set(acc.Tags()["scalars"])
        tags["images"] |= set(acc.Tags()["images"])
    assert {"train/loss_epoch", "val/loss", "val/f_measure", "val/map50", "test/f_measure"} <= tags["scalars"]
    assert "val/predictions" in tags["images"]


def test_checkpoint_has_stage_and_loads_as_g_and_h(tiny_run, tmp_path):
    from ego_lightning import checkpoints

    run_dir, _ = tiny_run
    ckpts = sorted((run_dir / "checkpoints").glob("*.ckpt"))
    assert any(c.name == "last.ckpt" for c in ckpts) and len(ckpts) >= 2  # best + last
    best = [c for c in ckpts if c.name != "last.ckpt"][0]
    ckpt = checkpoints.read(best, expect_stage="hand_net")
    meta = checkpoints.meta_of(ckpt)
    # Lightning's save order (callbacks, then the module) keeps both the run config and the stage
    assert (meta["stage"] == "hand_net" and meta["image_size"] == [128, 72]
            and meta["run_config"]["experiment"] == "hand_net")
    net = checkpoints.hand_net_from(ckpt)
    x = torch.rand(1, 3, 72, 128)
    with torch.no_grad():
        f = net.g(x)
        assert list(f.shape[1:]) == meta["feature_shape"]
        assert torch.equal(net.h(f)[0]["boxes"], net(x)[0]["boxes"])
    with pytest.raises(checkpoints.CheckpointError, match="is a checkpoint of stage 'hand_net'; this needs stage "
                                                          "'regressor', from `python -m ego_lightning.train"):
        checkpoints.read(best, expect_stage="regressor")
    old = torch.load(best, map_location="cpu", weights_only=False)
    del old["ego_lightning"]["format"]  # as written before the checkpoint module
    torch.save(old, tmp_path / "old.ckpt")
    with pytest.raises(checkpoints.CheckpointError, match="older ego_lightning.*retrain it.*stages prune"):
        checkpoints.read(tmp_path / "old.ckpt")


def test_run_resumes_from_last_checkpoint(tiny_run, tmp_path):
    """An interrupted run goes on from its last.ckpt: epoch and step count continue. Run with a constant learning rate:
    a one-cycle schedule ends with the epochs it was made for, so more epochs after a finished one would step past it
    (resuming an interrupted one-cycle run within its epochs is what `ckpt_path=` is for)."""
    _, data_dir = tiny_run
    const = ["model.scheduler.name=none", "model.warm_start.bypass_epochs=0", "model.warm_start.recon_epochs=0"]
    p = _train(tmp_path / "first", data_dir, *const, "trainer.max_epochs=1", "trainer.limit_train_batches=3")
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    ckpt = tmp_path / "first" / "checkpoints" / "last.ckpt"
    first = torch.load(ckpt, map_location="cpu", weights_only=False)
    p = _train(tmp_path / "resumed", data_dir, *const, f"ckpt_path={ckpt}",
               f"trainer.max_epochs={first['epoch'] + 2}", "trainer.limit_train_batches=2")
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    log = p.stdout + p.stderr
    assert "Restored all states from the checkpoint" in log or "Restoring states from the checkpoint" in log
    ck = torch.load(tmp_path / "resumed" / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    # one more epoch of two batches after the first run, continuing its step count
    assert ck["epoch"] == first["epoch"] + 1 and ck["global_step"] == first["global_step"] + 2
