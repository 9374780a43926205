"""The paper's future-box baselines (issue 12): the detection logs they read, each baseline trained end to end
through the real entry point's ``train()`` on the session's tiny hand network, and the hands-only net's learning."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import lightning as L
import numpy as np
import pytest
import torch
from _pipeline import TINY
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from ego_lightning.config import CONF_DIR
from ego_lightning.data.detections import (
    DetectionLogs,
    DetectionWindowDataModule,
    decode_frame,
    encode_frame,
    ensure_detection_logs,
)
from ego_lightning.data.errors import DataFormatError
from ego_lightning.data.features import data_fingerprint
from ego_lightning.data.formats.videos import ClipInfo, read_detections, write_boxes, write_detections, write_index
from ego_lightning.data.videos import InteractionVideos

RESULT_KEYS = ("precision", "recall", "f_measure", "dist_all", "dist_right")


# ---------------------------------------------------------------------------------------------------- the logs
def test_detection_log_round_trip_and_bad_rows(tmp_path):
    logs = {0: [{"hand": "my_right", "box": [1.0, 2.0, 30.5, 40.25], "score": 0.875}], 2: []}
    write_detections(tmp_path / "a.csv", logs)
    back = read_detections(tmp_path / "a.csv")
    assert back == {0: logs[0]}
    (tmp_path / "b.csv").write_text("frame,hand,x1,y1,x2,y2,score\n0,my_right,1,2,3,4,1.5\n")
    with pytest.raises(DataFormatError, match=r"b\.csv \[row 2\].*score 1.5 outside"):
        read_detections(tmp_path / "b.csv")
    (tmp_path / "c.csv").write_text("frame,hand,x1,y1,x2,y2\n0,my_right,1,2,3,4\n")
    with pytest.raises(DataFormatError, match=r"c\.csv.*missing columns \['score'\]"):
        read_detections(tmp_path / "c.csv")


def test_codes_round_trip_in_the_clips_pixels():
    dets = [{"hand": "your_left", "box": [100.0, 50.0, 180.0, 130.0], "score": 0.7},
            {"hand": "your_left", "box": [0.0, 0.0, 10.0, 10.0], "score": 0.2}]  # the top one per class is kept
    code = encode_frame(dets, (1280, 720))
    assert code.shape == (4, 5) and code[2, 4] == pytest.approx(0.7) and not code[[0, 1, 3]].any()
    back = [d for d in decode_frame(code, (1280, 720)) if d["score"] > 0]
    assert back[0]["hand"] == "your_left" and np.allclose(back[0]["box"], dets[0]["box"], atol=1e-3)


# ---------------------------------------------------------------------------------------------------- hands only
def _moving_clips(root, n_clips=16, n=60, size=(128, 72), seed=0):
    """Clips whose my_right box moves at a constant, per-clip velocity (frames are noise): the future is a linear
    extrapolation of the recent motion, which standing still cannot follow."""
    rng = np.random.default_rng(seed)
    (root / "clips").mkdir(parents=True)
    infos, logs = [], {}
    for i in range(n_clips):
        c = f"c{i:02d}"
        d = root / "clips" / c
        d.mkdir()
        for t in range(n):
            cv2.imwrite(str(d / f"frame_{t:06d}.jpg"), np.zeros((size[1], size[0], 3), np.uint8))
        x0, vx = rng.uniform(10, 50), rng.choice([-1, 1]) * rng.uniform(0.5, 1.0)
        boxes = {t: [{"hand": "my_right", "box": [x0 + vx * t + 30, 30.0, x0 + vx * t + 46, 46.0]}] for t in range(n)}
        write_boxes(root / "boxes" / f"{c}.csv", boxes)
        logs[c] = {t: [dict(b, score=0.9) for b in bs] for t, bs in boxes.items()}
        infos.append(ClipInfo(c, "push_trivet", 30.0, n))
    write_index(root, infos)
    return logs


def test_hands_only_learns_the_motion_that_no_motion_misses(tmp_path):
    from ego_lightning.modules.future_boxes import HandsOnlyModule

    root = tmp_path / "videos"
    logs = _moving_clips(root)
    videos = InteractionVideos(root)
    clips = sorted(videos.clips)

    def batches(c):
        n = videos.clips[c].num_frames
        yield [{h["hand"]: (h["box"], h["score"]) for h in logs[c].get(t, [])} for t in range(n)]

    folder, _, reused = ensure_detection_logs(tmp_path / "logs", clips, batches, lambda b: b, (128, 72),
                                              {c: (128, 72) for c in clips}, {"data_sha1": data_fingerprint(videos)})
    assert not reused and DetectionLogs(folder.folder).clips == {c: 60 for c in clips}
    again = ensure_detection_logs(tmp_path / "logs", clips, batches, lambda b: b, (128, 72), {}, {})
    assert again[2] is True  # a finished folder is reused, never rebuilt

    dm = DetectionWindowDataModule(logs_dir=str(folder.folder), root=str(root), k=5, delta=10, n_test=4, n_val=3,
                                   batch_size=64)
    L.seed_everything(0)
    model = HandsOnlyModule(k=5, delta=10, presence_threshold=0.5, widths=[64, 64, 32],
                            optimizer={"lr": 0.01, "weight_decay": 0.0}, output_dir=str(tmp_path / "run"),
                            figure_examples=0)
    trainer = L.Trainer(max_epochs=25, check_val_every_n_epoch=25, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False)
    trainer.fit(model, datamodule=dm)
    trainer.test(model, datamodule=dm)
    rep = model.test_report
    ours, still = rep["metrics"]["dist_right"]["mean"], rep["references"]["no_motion"]["metrics"]["dist_right"]["mean"]
    assert ours < 0.6 * still, (ours, still)  # in 1280x720 px: 10 frames of motion, mostly followed
    assert model.ridge["val"]["dist_right"] is not None  # the closed-form reference on the same inputs
    assert (tmp_path / "run" / "predictions" / "test.jsonl").is_file()


# ---------------------------------------------------------------------------------------------------- end to end
def _train(root, run, overrides):
    from ego_lightning.train import train

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[*overrides, *TINY, "logger=csv", f"paths.root_dir={root}",
                                                      f"paths.output_dir={run}", f"paths.log_dir={run}"])
    return train(cfg)[0]


def _assert_future_run(res, run, experiment):
    assert res["experiment"] == experiment
    for key in RESULT_KEYS:
        assert set(res["metrics"][key]) >= {"mean", "std", "n"}, key
        assert key in res["references"]["no_motion"]["metrics"], key
    lines = (run / "predictions" / "test.jsonl").read_text().splitlines()
    assert lines and all("method" in json.loads(line) for line in lines)
    assert res["extra"]["score_threshold_source"] == "validation"


def test_every_baseline_trains_and_writes_the_regressors_keys(tiny_pipeline):
    """hands_only, hand_crafted and ssd_future1 on the session's tiny hand network (from the stage store): the
    same results.json keys and predictions as the regressor, on the same test clips, and the no-motion reference
    of the same hand network (the logs' boxes of t are exactly h(F_t)'s)."""
    root = tiny_pipeline.root
    k10 = tiny_pipeline.results
    runs = {}
    for exp, extra in (("hands_only", ["scale.hands_only.epochs=1"]),
                       ("hand_crafted", ["scale.hand_crafted.epochs=1", "model.fit_clips=2", "model.fit_every=15",
                                         "scale.hand_crafted.kaze_every=30"]),
                       ("ssd_future1", ["scale.ssd_future.finetune_epochs=1"])):
        run = root / f"{exp}_run"
        res = _train(root, run, [f"+experiment={exp}", *extra])
        _assert_future_run(res, run, exp)
        assert res["upstream"]["hand_net"]["source"] == "stage_store"
        runs[exp] = res
    assert "ridge" in runs["hands_only"]["extra"] and runs["hands_only"]["extra"]["ridge"]["alpha"] > 0
    assert runs["hand_crafted"]["extra"]["kaze"]["test"]["frames"] > 0
    # another training seed reuses the fitted finder and every find (KazeCache): no KAZE pass, the same finder
    hc = ["+experiment=hand_crafted", "scale.hand_crafted.epochs=1", "model.fit_clips=2", "model.fit_every=15",
          "scale.hand_crafted.kaze_every=30"]
    seed1 = _train(root, root / "hand_crafted_seed1", [*hc, "seed=1", f"hand_net_ckpt={tiny_pipeline.hand_net_ckpt}"])
    seed1 = seed1["extra"]["kaze"]
    assert "cached" in seed1["fit"] and seed1["finder"] == runs["hand_crafted"]["extra"]["kaze"]["finder"]
    assert all(seed1[s]["kaze_passes"] == 0 and seed1[s]["cached_finds"] > 0 for s in ("train", "val", "test"))
    assert runs["ssd_future1"]["upstream"]["future_hand_net"]["source"] == "trained"  # hand_net_future1, once
    # nothing optimised, yet a checkpoint (the stage store refuses a run without one: `tables` trains it so)
    assert Path(runs["ssd_future1"]["extra"]["checkpoint"]).is_file()
    # the same test clips as the regressor's
    assert {r["extra"]["n_clips"] for r in runs.values()} == {k10["extra"]["n_clips"]}
    # a rerun of ssd_future1 reuses the fine-tuned SSD and its logs
    again = _train(root, root / "ssd_future1_again", ["+experiment=ssd_future1", "scale.ssd_future.finetune_epochs=1"])
    assert again["upstream"]["future_hand_net"]["source"] == "stage_store"
    assert again["upstream"]["method_logs"]["reused"] is True
    assert again["metrics"]["f_measure"] == runs["ssd_future1"]["metrics"]["f_measure"]


def test_the_fine_tuned_ssd_starts_from_stage_one(tiny_pipeline):
    """hand_net_future1's HandNetModule gets the stage-1 weights from its upstream before training."""
    from ego_lightning import checkpoints
    from ego_lightning.modules.hand_net import HandNetModule

    net = checkpoints.hand_net_from(checkpoints.read(tiny_pipeline.hand_net_ckpt, expect_stage="hand_net"))
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["+experiment=hand_net_future1", *TINY])
    assert cfg.data.future_offset == 30 and cfg.data.robot_frames
    from hydra.utils import instantiate

    m: HandNetModule = instantiate(cfg.model, hand_net=net, hand_net_ckpt=tiny_pipeline.hand_net_ckpt)
    for k, v in net.state_dict().items():
        assert torch.equal(m.net.state_dict()[k], v), k


def test_base_ssd_drives_the_robot(tiny_pipeline, tmp_path):
    """Table IV's "Base SSD" rows run: ``rollout perception=ssd_future`` with a hand-network checkpoint (the SSD;
    here the session's tiny stage-1 network stands in for a future-annotation one) scores an episode, and a
    regressor checkpoint given as the SSD is refused by name."""
    from hydra.core.hydra_config import HydraConfig

    from ego_lightning.checkpoints import CheckpointError
    from ego_lightning.rollout import rollout

    def cfg_of(out, ckpt):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="rollout", return_hydra_config=True,
                          overrides=["perception=ssd_future", "control=ik", "episodes=1", "videos=0",
                                     "sim.image_size=[128,72]", "sim.frames.push_trivet=45", f"perception_ckpt={ckpt}",
                                     f"paths.output_dir={out}"])
        HydraConfig.instance().set_config(cfg)
        return cfg

    res = rollout(cfg_of(tmp_path / "ssd", tiny_pipeline.hand_net_ckpt))
    assert "status" not in res["extra"] and res["metrics"]["push_trivet/success_rate"]["n"] == 1
    assert res["upstream"]["future_hand_net"]["ckpt"] == tiny_pipeline.hand_net_ckpt
    with pytest.raises(CheckpointError, match="stage 'regressor'; this needs stage 'hand_net'"):
        rollout(cfg_of(tmp_path / "bad", tiny_pipeline.regressor_ckpt))


def test_a_kaze_find_that_another_run_holds_is_left_for_later(tmp_path):
    """KazeCache.locked: the lock of a finds file held elsewhere (another seed's run) is reported at once with
    wait=False (the clip is then found last, from the cache), and taken once it is released."""
    from filelock import FileLock

    from ego_lightning.modules.future_boxes import KazeCache

    cache = KazeCache(tmp_path, "sha")
    path = cache.finds_path("digest", 30, "clip_000")
    with FileLock(str(path.parent / f".{path.name}.lock")):  # another run finding this clip
        with cache.locked(path, wait=False) as got:
            assert got is False
    with cache.locked(path, wait=False) as got:
        assert got is True
        with cache.locked(path, wait=False) as again:  # held here now: a second taker is told so
            assert again is False


def test_the_hand_object_state_is_offsets_from_the_two_objects():
    """The hand-crafted state: a seen hand's offsets from each object, zeros for an unseen one; a batch gives
    each window's state."""
    from ego_lightning.models.future_boxes import STATE_DIM, hand_object_state

    hands = np.zeros((4, 5), np.float32)
    hands[1] = (0.5, 0.4, 0.1, 0.1, 0.9)  # seen
    hands[2] = (0.9, 0.9, 0.1, 0.1, 0.1)  # under the presence threshold
    objects = np.array([[0.2, 0.2], [0.6, 0.1]], np.float32)
    state = hand_object_state(hands, objects, 0.5).reshape(4, 5)
    np.testing.assert_allclose(state[1], [1.0, 0.3, 0.2, -0.1, 0.3], atol=1e-6)
    assert not state[[0, 2, 3]].any()
    batch = hand_object_state(np.stack([hands, hands[::-1]]), np.stack([objects, objects[::-1]]), 0.5)
    assert batch.shape == (2, STATE_DIM)
    np.testing.assert_array_equal(batch[1], hand_object_state(hands[::-1], objects[::-1], 0.5))
