"""One checkpoint module: clear errors for bad files, each file opened once per run, and validation gathered over
DDP processes (the same threshold and metrics as one process)."""

import inspect
import json
from pathlib import Path

import pytest
import torch
from _pipeline import TINY, run_cli, run_main
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from ego_lightning import checkpoints
from ego_lightning.config import CONF_DIR

PKG = str(Path(checkpoints.__file__).resolve().parent)


def test_bad_files_are_clear_errors_naming_the_file(tmp_path, tiny_pipeline):
    with pytest.raises(checkpoints.CheckpointError, match="missing.ckpt: the checkpoint file does not exist"):
        checkpoints.read(tmp_path / "missing.ckpt")
    with pytest.raises(checkpoints.CheckpointError, match="not a file"):
        checkpoints.read(tmp_path)
    junk = tmp_path / "notes.txt"
    junk.write_text("not a checkpoint")
    with pytest.raises(checkpoints.CheckpointError, match="notes.txt: not a PyTorch checkpoint"):
        checkpoints.read(junk)
    plain = tmp_path / "plain.pt"
    torch.save({"weights": torch.zeros(2)}, plain)
    with pytest.raises(checkpoints.CheckpointError, match="plain.pt: not a Lightning checkpoint"):
        checkpoints.read(plain)
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {}}, foreign)
    with pytest.raises(checkpoints.CheckpointError, match="foreign.ckpt: not an ego_lightning checkpoint"):
        checkpoints.read(foreign)
    # a regressor checkpoint is not a hand network, and the message says what to run
    with pytest.raises(checkpoints.CheckpointError, match="stage 'regressor'; this needs stage 'hand_net', from "
                                                          "`python -m ego_lightning.train \\+experiment=hand_net`"):
        checkpoints.read(tiny_pipeline.regressor_ckpt, expect_stage="hand_net")
    wrong = torch.load(tiny_pipeline.hand_net_ckpt, map_location="cpu", weights_only=False)
    wrong["hyper_parameters"]["autoencoder"]["width"] = 0.25  # another architecture than its weights
    torch.save(wrong, tmp_path / "wrong.ckpt")
    with pytest.raises(checkpoints.CheckpointError, match="wrong.ckpt: its weights do not fit"):
        checkpoints.hand_net_from(checkpoints.read(tmp_path / "wrong.ckpt"))


def test_the_regressor_checkpoint_holds_the_whole_perception(tiny_pipeline):
    ckpt = checkpoints.read(tiny_pipeline.regressor_ckpt, expect_stage="regressor")
    p = checkpoints.regressor_from(ckpt)
    meta = checkpoints.meta_of(ckpt)
    assert p.k == 10 and p.delta == 30 and p.score_threshold == meta["score_threshold"]
    assert meta["run_config"]["hand_net_ckpt"] == tiny_pipeline.hand_net_ckpt  # resolved before the save
    hn = checkpoints.hand_net_from(checkpoints.read(tiny_pipeline.hand_net_ckpt))
    for k, v in hn.state_dict().items():  # g and h are the hand network's, frozen
        assert torch.equal(p.hand_net.state_dict()[k], v), k


def test_a_chained_run_opens_each_checkpoint_once(tiny_pipeline, monkeypatch):
    """A K=5 run on the session's hand network (from the store), in-process: our code calls torch.load on the
    hand-network file once; Lightning's own reload of the best checkpoint for the test does not count."""
    from ego_lightning.train import train

    calls = []
    real = torch.load

    def counting(f, *a, **kw):
        caller = Path(inspect.stack()[1].filename).resolve()
        if str(caller).startswith(PKG):
            calls.append((str(caller.name), str(f)))
        return real(f, *a, **kw)

    monkeypatch.setattr(torch, "load", counting)
    GlobalHydra.instance().clear()
    root, run = tiny_pipeline.root, tiny_pipeline.root / "k5_counted"
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["+experiment=k5", *TINY, "logger=csv", f"paths.root_dir={root}",
                                                      f"paths.output_dir={run}", f"paths.log_dir={run}"])
    res, _ = train(cfg)
    assert res["upstream"]["hand_net"]["source"] == "stage_store"
    assert calls == [("checkpoints.py", tiny_pipeline.hand_net_ckpt)]


def _validate(ckpt, root, out, *trainer):
    """``eval split=val``: under DDP from the command line (Lightning's launcher re-runs it per process), else in
    this process."""
    args = [f"ckpt_path={ckpt}", "split=val", f"hydra.run.dir={out}", *trainer]
    if trainer:
        run_cli("eval", args, root, timeout=400)
    else:
        run_main("eval", args, root)
    return json.loads((out / "results.json").read_text())["metrics"]


def test_validation_of_the_regressor_under_ddp_is_gathered(tiny_pipeline, tmp_path):
    """`trainer=ddp trainer.devices=2` (CPU, gloo): each process validates half the set, the records are gathered,
    so the threshold and the metrics are those of one process (the hand network's: ``test_train.py``). The loss is a
    mean of per-batch losses, and the batches differ, so it only agrees to 1e-3."""
    ckpt = tiny_pipeline.regressor_ckpt
    one = _validate(ckpt, tiny_pipeline.root, tmp_path / "one")
    two = _validate(ckpt, tiny_pipeline.root, tmp_path / "two", "trainer=ddp", "trainer.devices=2")
    assert set(one) == set(two)
    exact = [k for k in one if "loss" not in k]
    assert "score_threshold" in exact and "f_measure" in exact
    assert {k: two[k] for k in exact} == {k: one[k] for k in exact}
    for k in set(one) - set(exact):
        assert two[k] == pytest.approx(one[k], rel=1e-3), k


def test_resuming_on_another_hand_network_is_refused(tiny_pipeline):
    """``ckpt_path=`` of a regressor run with a hand network other than the one the run resolves: r would train on
    one g's features while its h is another's, so the pipeline refuses it with a clear error."""
    from omegaconf import OmegaConf

    from ego_lightning import pipeline
    from ego_lightning.models.hand_net import HandNet
    from ego_lightning.utils.errors import UserError

    meta = checkpoints.meta_of(checkpoints.read(tiny_pipeline.regressor_ckpt))
    cfg = OmegaConf.create(meta["run_config"])
    cfg.ckpt_path = tiny_pipeline.regressor_ckpt
    same = checkpoints.hand_net_from(checkpoints.read(tiny_pipeline.hand_net_ckpt))
    pipeline._check_resume(cfg, same)  # the hand network it was trained on: fine
    other = HandNet.from_config(**same.config)  # random weights
    with pytest.raises(UserError, match="trained on another hand network"):
        pipeline._check_resume(cfg, other)


def test_an_upstream_checkpoint_may_be_given_as_its_run_directory(tiny_pipeline):
    """``perception_ckpt=`` / ``hand_net_ckpt=`` (``pipeline.resolve_stage_ckpt``) take a run directory as `predict`
    does: its tested checkpoint, the same one as the file."""
    from pathlib import Path

    from ego_lightning.pipeline import resolve_stage_ckpt

    assert Path(tiny_pipeline.run).is_dir()
    as_dir = resolve_stage_ckpt(None, str(tiny_pipeline.run), "k10", expect_stage="regressor")
    as_file = resolve_stage_ckpt(None, tiny_pipeline.regressor_ckpt, "k10", expect_stage="regressor")
    assert as_dir["ckpt"] == as_file["ckpt"] and as_dir["key"] == as_file["key"]
