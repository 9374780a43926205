"""The stage store: config hash, reuse, train-once under a lock, and checkpoint validation with clear errors."""

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from test_regressor import make_hand_net_ckpt

from ego_lightning.utils import stages
from ego_lightning.utils.run import UserError

ROOT = Path(__file__).resolve().parent.parent


def _cfg(**over):
    base = {"experiment": "hand_net", "seed": 0, "data_seed": 0,
            "model": {"_target_": "M", "width": 1, "log_images": 4},
            "data": {"batch_size": 8, "num_workers": 0, "cache_dir": "/a", "synthetic": {"data_dir": "/x", "seed": 0}},
            "scale": {"name": "tiny", "hand_net_epochs": 2, "regressor_epochs": 2},
            "trainer": {"max_epochs": 2, "accelerator": "cpu", "default_root_dir": "/out"},
            "paths": {"output_dir": "/out"}}
    cfg = OmegaConf.create(base)
    for k, v in over.items():
        OmegaConf.update(cfg, k, v)
    return cfg


def test_hash_ignores_paths_workers_and_logging_but_not_what_decides_the_result():
    key = stages.config_hash(stages.deciding_config(_cfg()))
    same = [{"data.cache_dir": "/b"}, {"data.num_workers": 4}, {"data.synthetic.data_dir": "/y"},
            {"model.log_images": 0}, {"paths.output_dir": "/else"}, {"trainer.accelerator": "gpu"}]
    for over in same:
        assert stages.config_hash(stages.deciding_config(_cfg(**over))) == key, over
    for over in [{"seed": 1}, {"data_seed": 1}, {"model.width": 2}, {"data.batch_size": 4},
                 {"scale.hand_net_epochs": 3}, {"trainer.max_epochs": 3}]:
        assert stages.config_hash(stages.deciding_config(_cfg(**over))) != key, over
    # keys another stage's schedule sets can be left out of the hash
    k1 = stages.config_hash(stages.deciding_config(_cfg(), ["regressor_epochs"]))
    assert k1 == stages.config_hash(stages.deciding_config(_cfg(**{"scale.regressor_epochs": 9}), ["regressor_epochs"]))


def test_hand_net_key_ignores_the_interaction_clips_but_the_regressor_key_does_not():
    base = _cfg(**{"scale.clips": 47, "scale.val_clips": 4})
    more = _cfg(**{"scale.clips": 120, "scale.val_clips": 10})
    key = lambda cfg, stage: stages.config_hash(stages.deciding_config(cfg, stages.hash_ignore_of(stage)))
    assert key(base, "hand_net") == key(more, "hand_net")
    assert key(base, "regressor") != key(more, "regressor")
    assert key(base, "hand_net") != key(_cfg(**{"scale.clips": 47, "scale.egohands_frames_per_video": 9}), "hand_net")


def test_stage_trains_once_under_the_lock_and_is_reused(tmp_path, monkeypatch):
    import ego_lightning.train as train_mod

    calls = []

    def fake_train(cfg):
        calls.append(cfg.paths.output_dir)
        time.sleep(0.5)  # long enough for the other job to be waiting on the lock
        ck = Path(cfg.paths.output_dir) / "checkpoints" / "best.ckpt"
        ck.parent.mkdir(parents=True)
        ck.write_bytes(b"x")
        return {"metrics": {"f_measure": {"mean": 1.0}}}, {"checkpoint": str(ck)}

    monkeypatch.setattr(train_mod, "train", fake_train)
    recs = []
    jobs = [threading.Thread(target=lambda: recs.append(stages.ensure_stage(_cfg(), tmp_path, "hand_net")))
            for _ in range(2)]
    for j in jobs:
        j.start()
    for j in jobs:
        j.join()
    assert len(calls) == 1
    assert sorted(r["reused"] for r in recs) == [False, True]
    assert recs[0]["ckpt"] == recs[1]["ckpt"] and Path(recs[0]["ckpt"]).is_file()
    assert stages.ensure_stage(_cfg(), tmp_path, "hand_net")["reused"] and len(calls) == 1
    # another seed is another hand network
    stages.ensure_stage(_cfg(seed=1), tmp_path, "hand_net")
    assert len(calls) == 2
    # a record whose checkpoint vanished is retrained
    Path(recs[0]["ckpt"]).unlink()
    assert not stages.ensure_stage(_cfg(), tmp_path, "hand_net")["reused"] and len(calls) == 3


def test_bad_hand_net_checkpoints_are_clear_errors(tmp_path):
    with pytest.raises(UserError, match="hand_net_ckpt=.*missing.ckpt: the file does not exist"):
        stages.load_hand_net_checked(tmp_path / "missing.ckpt")
    junk = tmp_path / "notes.txt"
    junk.write_text("not a checkpoint")
    with pytest.raises(UserError, match="notes.txt: not a PyTorch checkpoint"):
        stages.load_hand_net_checked(junk)
    other = make_hand_net_ckpt(tmp_path / "reg.ckpt", stage="regressor")
    with pytest.raises(UserError, match="reg.ckpt: a 'regressor' checkpoint; expected a 'hand_net'"):
        stages.load_hand_net_checked(other)
    wrong = make_hand_net_ckpt(tmp_path / "wrong.ckpt")
    ck = torch.load(wrong, weights_only=False)
    ck["hyper_parameters"]["autoencoder"]["width"] = 0.25  # another architecture than its weights
    torch.save(ck, wrong)
    with pytest.raises(UserError, match="wrong.ckpt: its weights do not fit"):
        stages.load_hand_net_checked(wrong)
    plain = tmp_path / "plain.pt"
    torch.save({"weights": torch.zeros(2)}, plain)
    with pytest.raises(UserError, match="plain.pt: not a Lightning checkpoint"):
        stages.load_hand_net_checked(plain)


def test_cli_names_a_bad_hand_net_ckpt(tmp_path):
    r = subprocess.run([sys.executable, "-m", "ego_lightning.train", "+experiment=k10", "scale=tiny",
                        f"hand_net_ckpt={tmp_path / 'nope.ckpt'}", f"hydra.run.dir={tmp_path / 'run'}",
                        f"paths.data_dir={tmp_path / 'data'}"], check=False, cwd=ROOT, capture_output=True, text=True, timeout=180,
                       env=dict(os.environ, OMP_WAIT_POLICY="PASSIVE"))
    assert r.returncode == 2
    assert "nope.ckpt: the file does not exist" in r.stderr and "Traceback" not in r.stderr


def test_a_plain_finished_run_can_be_registered_and_is_then_reused(tmp_path, monkeypatch):
    import ego_lightning.train as train_mod

    monkeypatch.setattr(train_mod, "train", lambda cfg: pytest.fail("must not train: a finished run is registered"))
    run = tmp_path / "runs" / "hand_net"
    (run / "checkpoints").mkdir(parents=True)
    ck = run / "checkpoints" / "epoch_001.ckpt"
    ck.write_bytes(b"x")
    cfg = _cfg(**{"paths.stage_store": str(tmp_path / "store"), "scale.regressor_epochs": 7})
    rec = stages.register_run(cfg, "hand_net", ck, run)
    assert rec["run_dir"] == str(run)
    again = stages.ensure_stage(_cfg(), tmp_path / "store", "hand_net")  # other regressor epochs: same hand network
    assert again["reused"] and again["ckpt"] == str(ck)
    assert stages.register_run(cfg, "hand_net", None, run) is None
