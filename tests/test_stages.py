"""The stage store: per-stage keys (own scale subtree, data versions, upstream key), reuse, train-once under a lock,
registering a plain run, and `python -m ego_lightning.stages list|prune`."""

import json
import threading
import time
from pathlib import Path

import pytest
from _pipeline import run_cli
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from ego_lightning import pipeline
from ego_lightning.config import CONF_DIR
from ego_lightning.utils import stages as store


def _cfg(experiment="hand_net", *over, root="/r"):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="train", overrides=[f"+experiment={experiment}", "scale=tiny",
                                                       f"paths.root_dir={root}", f"paths.output_dir={root}/run",
                                                       f"paths.log_dir={root}/run", *over])


def key(*args, **kw):
    return pipeline.store_key(_cfg(*args), **kw)["key"]


def test_key_ignores_paths_workers_and_logging_but_not_what_decides_the_result():
    base = key("hand_net")
    for over in ["data.num_workers=2", "model.log_images=0", "trainer.accelerator=gpu", "paths.data_dir=/else"]:
        assert key("hand_net", over) == base, over
    assert pipeline.store_key(_cfg("hand_net", root="/other"))["key"] == base
    for over in ["seed=1", "data_seed=1", "model.optimizer.lr=0.01", "scale.batch_size=4", "scale.hand_net.epochs=3",
                 "scale.egohands.frames_per_video=9", "data.root=/real/egohands", "trainer=ddp",
                 "+trainer.limit_val_batches=0.5", "optimized_metric=val/loss"]:
        assert key("hand_net", over) != base, over


def test_each_stage_hashes_its_own_scale_subtree_and_the_data_it_reads():
    hn, reg = key("hand_net"), key("k10")
    # more interaction clips, other splits or schedules of later stages: the same hand network
    for over in ["scale.videos.clips=120", "scale.regressor.val_clips=10", "scale.regressor.epochs=9",
                 "scale.robot_logs.logs=9", "scale.manipulation.epochs=1", "scale.rollout.episodes=1"]:
        assert key("hand_net", over) == hn, over
    for over in ["scale.videos.clips=120", "scale.regressor.val_clips=10", "scale.regressor.train_stride=3"]:
        assert key("k10", over) != reg, over
    assert key("k10", "scale.hand_net.epochs=5") == reg  # reaches r only through the upstream's key
    assert pipeline.store_key(_cfg("k10"), upstream_keys={"hand_net": "a"})["key"] != \
        pipeline.store_key(_cfg("k10"), upstream_keys={"hand_net": "b"})["key"]
    assert pipeline.store_key(_cfg("hand_net"))["versions"] == {"egohands": pipeline.kind_version("egohands"),
                                                               "robot_frames": pipeline.kind_version("robot_frames")}
    # the labelled robot-camera frames count for the hand network (their scale subtree, their version), and only there
    for over in ["scale.robot_frames.episodes=3", "data.robot_frames=false"]:
        assert key("hand_net", over) != hn, over
    assert key("k10", "scale.robot_frames.episodes=3") == reg
    assert pipeline.store_key(_cfg("k10"))["versions"] == {"videos": pipeline.kind_version("videos")}


def test_a_new_world_version_retrains_only_what_reads_that_kind(monkeypatch):
    from ego_lightning.data import synthetic

    hn, reg = key("hand_net"), key("k10")
    real = synthetic.kind_version
    monkeypatch.setattr(pipeline, "kind_version", lambda kind: real(kind) + ("-new" if kind == "videos" else ""))
    assert key("hand_net") == hn and key("k10") != reg
    monkeypatch.setattr(pipeline, "kind_version", lambda kind: real(kind) + ("-new" if kind == "egohands" else ""))
    assert key("hand_net") != hn and key("k10") == reg


def _fake_train(calls):
    def fake_train(cfg):
        calls.append(cfg.paths.output_dir)
        time.sleep(0.5)  # long enough for the other job to be waiting on the lock
        ck = Path(cfg.paths.output_dir) / "checkpoints" / "best.ckpt"
        ck.parent.mkdir(parents=True)
        ck.write_bytes(b"x")
        return {"metrics": {"f_measure": {"mean": 1.0}}}, {"checkpoint": str(ck)}

    return fake_train


def test_stage_trains_once_under_the_lock_and_is_reused(tmp_path, monkeypatch):
    """Two sweep jobs needing the same hand network: one trains it, the other waits and reuses it (training itself
    is replaced: it is slow and not what this test is about)."""
    import ego_lightning.train as train_mod

    calls = []
    monkeypatch.setattr(train_mod, "train", _fake_train(calls))
    up = lambda *o: _cfg("hand_net", *o, root=str(tmp_path))  # noqa: E731
    recs = []
    jobs = [threading.Thread(target=lambda: recs.append(pipeline.ensure_stage(up()))) for _ in range(2)]
    for j in jobs:
        j.start()
    for j in jobs:
        j.join()
    assert len(calls) == 1
    assert sorted(r["reused"] for r in recs) == [False, True]
    assert recs[0]["ckpt"] == recs[1]["ckpt"] and Path(recs[0]["ckpt"]).is_file()
    assert recs[0]["versions"] == {"egohands": pipeline.kind_version("egohands"),
                                   "robot_frames": pipeline.kind_version("robot_frames")}
    assert pipeline.ensure_stage(up())["reused"] and len(calls) == 1
    pipeline.ensure_stage(up("seed=1"))  # another seed is another hand network
    assert len(calls) == 2
    Path(recs[0]["ckpt"]).unlink()  # a record whose checkpoint vanished is retrained
    assert not pipeline.ensure_stage(up())["reused"] and len(calls) == 3


def test_table4_finds_its_perception_through_the_regressors_own_upstream(tmp_path, monkeypatch):
    """table4's perception is the store's K=10 run of its seeds: its key is found without training (through the
    hand network's key), it is trained once when missing (its hand network first, with the callbacks it names, not
    table4's rollouts), and then reused; a given perception_ckpt wins."""
    import ego_lightning.train as train_mod

    hn = key("hand_net")
    table4 = _cfg("table4", root=str(tmp_path))
    keys = pipeline.upstream_keys(table4)
    assert keys == {"regressor": pipeline.store_key(_cfg("k10"), upstream_keys={"hand_net": hn})["key"],
                    "future_hand_net": pipeline.store_key(_cfg("hand_net_future1"), upstream_keys={"hand_net": hn})[
                        "key"]}  # the "Base SSD" rows' SSD, fine-tuned from the same hand network
    calls = []

    def fake_train(cfg):  # what train() would do: its own prepare() first (so the hand network is resolved), then fit
        if cfg.get("pipeline") and cfg.pipeline.upstream:
            pipeline.prepare(cfg, cfg.pipeline.upstream, cfg.pipeline.get("choices"))
        calls.append((cfg.experiment, OmegaConf.select(cfg, "callbacks.sim_rollout") is not None))
        ck = Path(cfg.paths.output_dir) / "checkpoints" / "best.ckpt"
        ck.parent.mkdir(parents=True)
        ck.write_bytes(b"x")
        return {"metrics": {}}, {"checkpoint": str(ck)}

    monkeypatch.setattr(train_mod, "train", fake_train)
    monkeypatch.setattr(pipeline.checkpoints, "read", lambda path, expect_stage=None: {"state_dict": {}})
    monkeypatch.setattr(pipeline.checkpoints, "hand_net_from", lambda ckpt: _StubNet())
    monkeypatch.setattr(pipeline, "attach_features", lambda cfg, net: {"cache": _StubCache(), "seconds": 0.0,
                                                                         "reused": True, "generation_s": 0.0})
    got = pipeline.prepare(table4, table4.pipeline.upstream)
    # the hand network, then r, then the future-annotation SSD from that hand network; no rollouts in any
    assert calls == [("hand_net", False), ("k10", False), ("hand_net_future1", False)]
    assert got["upstream"]["regressor"]["key"] == keys["regressor"]
    assert got["upstream"]["future_hand_net"]["key"] == keys["future_hand_net"]
    assert table4.callbacks.sim_rollout.perception_ckpt == got["upstream"]["regressor"]["ckpt"]
    assert table4.callbacks.sim_rollout.ssd_future_ckpt == got["upstream"]["future_hand_net"]["ckpt"]
    again = _cfg("table4", root=str(tmp_path))
    assert pipeline.prepare(again, again.pipeline.upstream)["upstream"]["regressor"]["source"] == "stage_store"
    assert len(calls) == 3
    given = _cfg("table4", f"callbacks.sim_rollout.perception_ckpt={tmp_path / 'mine.ckpt'}", root=str(tmp_path))
    assert pipeline.prepare(given, given.pipeline.upstream)["upstream"]["regressor"]["source"] == "given"


class _StubNet:
    image_size = (128, 72)

    def state_dict(self):
        return {}


class _StubCache:
    folder, key = Path("/features"), "k"


def test_a_plain_finished_run_is_registered_and_then_reused(tmp_path, monkeypatch):
    import ego_lightning.train as train_mod

    monkeypatch.setattr(train_mod, "train", lambda cfg: pytest.fail("must not train: a finished run is registered"))
    cfg = _cfg("hand_net", "scale.regressor.epochs=7", root=str(tmp_path))
    pipeline.prepare(cfg)  # what `train` runs first: it writes the run's store key into its config
    run = tmp_path / "runs" / "hand_net"
    (run / "checkpoints").mkdir(parents=True)
    ck = run / "checkpoints" / "epoch_001.ckpt"
    ck.write_bytes(b"x")
    rec = train_mod.register_run(cfg, ck, run)
    assert rec["run_dir"] == str(run) and rec["key"] == cfg.store.key
    again = pipeline.ensure_stage(_cfg("hand_net", root=str(tmp_path)))  # other regressor epochs: same hand network
    assert again["reused"] and again["ckpt"] == str(ck)
    assert train_mod.register_run(cfg, None, run) is None


def _entry(root, stage, key, ckpt, **extra):
    rec = store.record(root, stage, key, store.stage_dir(root, stage, key), ckpt, {}, **extra)
    return rec


def test_stages_list_and_prune(tmp_path):
    root = tmp_path / "stages"
    good = tmp_path / "good.ckpt"
    good.write_bytes(b"x")
    v = pipeline.kind_version("egohands")
    _entry(root, "hand_net", "aaaa", good, versions={"egohands": v})
    _entry(root, "hand_net", "bbbb", tmp_path / "gone.ckpt", versions={"egohands": v})
    _entry(root, "hand_net", "cccc", good, versions={"egohands": "world-0-f1"})
    _entry(root, "regressor", "dddd", good, versions={"videos": "root:/real/videos"})
    old = store.stage_dir(root, "hand_net", "eeee") / store.STAGE_FILE  # a record from before the store format
    old.parent.mkdir(parents=True)
    old.write_text(json.dumps({"stage": "hand_net", "key": "eeee", "ckpt": str(good), "run_dir": str(old.parent)}))
    r = run_cli("stages", ["list", "--store", str(root)], tmp_path)
    lines = {ln.split()[1]: ln for ln in r.stdout.splitlines()[1:-1]}
    assert set(lines) == {"aaaa", "bbbb", "cccc", "dddd", "eeee"}
    assert lines["aaaa"].endswith(" ok") and lines["dddd"].endswith(" ok")
    assert "is gone" in lines["bbbb"] and "world-0-f1" in lines["cccc"] and "older ego_lightning" in lines["eeee"]
    assert store.lookup(root, "hand_net", "eeee") is None  # an old entry is never handed out
    r = run_cli("stages", ["prune", "--store", str(root)], tmp_path)
    assert "3 entries removed" in r.stdout
    assert {e["key"] for e in store.entries(root)} == {"aaaa", "dddd"}
    assert not (root / "hand_net" / "cccc").exists()
    r = run_cli("stages", ["list", "--store", str(tmp_path / "nothing")], tmp_path, expect_rc=2)
    assert "no stage store there" in r.stderr


def test_cli_names_a_bad_hand_net_ckpt(tmp_path):
    r = run_cli("train", ["+experiment=k10", "scale=tiny", f"hand_net_ckpt={tmp_path / 'nope.ckpt'}",
                          f"hydra.run.dir={tmp_path / 'run'}"], tmp_path, expect_rc=2)
    assert "nope.ckpt: the checkpoint file does not exist" in r.stderr and "Traceback" not in r.stderr
