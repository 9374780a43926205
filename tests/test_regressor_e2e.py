"""`+experiment=k10 scale=tiny` from nothing to results.json: data, hand network (stage store), features, r, test.

A second run with another K reuses the hand network and the feature cache instead of rebuilding them, and
`python -m ego_lightning.eval` reproduces a run's test metrics from its checkpoint alone.
"""

import json
import shutil
from pathlib import Path

from _pipeline import TINY, run_main

from ego_lightning.classes import HAND_CLASSES
from ego_lightning.evaluation.metrics import METRIC_KEYS
from ego_lightning.evaluation.predictions import read_predictions, recompute_metrics
from ego_lightning.utils.run import RESULT_KEYS


def test_k10_chains_from_nothing_to_results(tiny_pipeline):
    run, res, root = tiny_pipeline.run, tiny_pipeline.results, tiny_pipeline.root
    assert set(RESULT_KEYS) <= set(res)
    assert res["stage"] == "regressor" and res["experiment"] == "k10"
    for block in (res["metrics"], res["references"]["no_motion"]["metrics"]):
        assert set(METRIC_KEYS) <= set(block)
        assert block["f_measure"]["n"] == 4  # the tiny scale's 4 test clips
    assert set(res["metrics_per_class"]) == set(HAND_CLASSES)
    hn = res["upstream"]["hand_net"]
    assert hn["source"] == "trained" and Path(hn["ckpt"]).is_file()
    assert Path(hn["run_dir"]).parent.parent == root / "outputs" / "stages"
    assert (Path(hn["run_dir"]) / "results.json").is_file()
    assert res["upstream"]["feature_cache"]["reused"] is False
    assert set(res["upstream"]["data_versions"]) == {"videos"}
    for key in ("wall_s", "hand_net_s", "feature_cache_s", "train_s", "test_s"):
        assert res["timing"][key] > 0, key
    # the clips were drawn in the background while the hand network trained, so the feature step waited for none
    assert res["timing"]["data_generation_background_s"] > 0 and res["timing"]["data_generation_s"] == 0
    # the run's config names what it was built from, so its checkpoint can be evaluated on its own
    assert res["config"]["hand_net_ckpt"] == hn["ckpt"]
    assert Path(res["config"]["data"]["features_dir"]) == Path(res["upstream"]["feature_cache"]["dir"])
    # the printed table and the exact boxes the metrics counted
    assert "regressor K=10" in tiny_pipeline.stdout and "no motion" in tiny_pipeline.stdout
    lines = read_predictions(run / "predictions" / "test.jsonl")
    assert len(lines) == res["extra"]["n_frames"] and all(d["target_frame"] == d["frame"] + 30 for d in lines)
    from ego_lightning.data.videos import InteractionVideos

    videos = InteractionVideos(next((root / "data" / "synthetic").glob("videos-*/videos")))
    boxes = {c: videos.boxes(c) for c in {d["clip_id"] for d in lines}}
    again = recompute_metrics(run / "predictions" / "test.jsonl", lambda c, f: boxes[c].get(f, []))
    assert again["method"]["metrics"]["f_measure"]["mean"] == res["metrics"]["f_measure"]["mean"]
    assert again["no_motion"]["metrics"]["dist_all"]["n"] == res["references"]["no_motion"]["metrics"]["dist_all"]["n"]
    assert (run / "figures" / "future_boxes.png").stat().st_size > 1000
    assert list((run / "tensorboard").glob("events.*"))


def test_k1_reuses_the_hand_network_and_the_feature_cache(tiny_pipeline):
    """... and trains with the optional head loss through the real path (logged beside the paper's loss)."""
    res, root = tiny_pipeline.results, tiny_pipeline.root
    run1 = root / "k1"
    run_main("train", ["+experiment=k1", *TINY, "logger=csv", "model.head_loss_weight=1.0", f"hydra.run.dir={run1}"],
             root)
    res1 = json.loads((run1 / "results.json").read_text())
    assert res1["upstream"]["hand_net"]["source"] == "stage_store"
    assert res1["upstream"]["hand_net"]["ckpt"] == tiny_pipeline.hand_net_ckpt
    assert res1["upstream"]["feature_cache"] == {**res["upstream"]["feature_cache"], "reused": True}
    assert res1["timing"]["hand_net_s"] == 0 and res1["timing"]["feature_cache_s"] == 0
    assert res1["extra"]["k"] == 1
    logged = "".join(p.read_text() for p in run1.rglob("metrics.csv"))
    assert "train/head_loss" in logged and "train/total_loss" in logged


def _metrics(res):
    return {k: v["mean"] for k, v in res["metrics"].items()}, \
        {k: v["mean"] for k, v in res["references"]["no_motion"]["metrics"].items()}


def test_eval_reproduces_the_test_metrics_from_the_checkpoint_alone(tiny_pipeline, tmp_path):
    """Lightning's own save order (callbacks before the module) keeps the run config; the feature folder and the
    hand-network file are gone, and eval rebuilds the features from the g inside the regressor checkpoint."""
    root = tiny_pipeline.root
    ckpt = tmp_path / "k10.ckpt"
    shutil.copy(tiny_pipeline.regressor_ckpt, ckpt)
    out = tmp_path / "eval"
    moved = tmp_path / "features_moved"
    features = Path(tiny_pipeline.results["config"]["data"]["features_dir"])
    hand_net = Path(tiny_pipeline.hand_net_ckpt)
    shutil.move(features, moved)
    shutil.move(hand_net, tmp_path / "hand_net_moved.ckpt")
    try:
        r = run_main("eval", [f"ckpt_path={ckpt}", f"hydra.run.dir={out}"], root)
    finally:
        shutil.move(tmp_path / "hand_net_moved.ckpt", hand_net)
    res = json.loads((out / "results.json").read_text())
    assert res["stage"] == "regressor" and res["experiment"] == "eval:k10"
    assert _metrics(res) == _metrics(tiny_pipeline.results)
    assert res["upstream"]["feature_cache"]["reused"] is False and Path(res["upstream"]["feature_cache"]["dir"]).name \
        == features.name  # keyed by g's weights: the same folder name as the run's
    assert "regressor K=10" in r.stdout
    assert (out / "predictions" / "test.jsonl").is_file()


def test_eval_of_a_hand_network_checkpoint(tiny_pipeline, tmp_path):
    out = tmp_path / "eval_hn"
    run_main("eval", [f"ckpt_path={tiny_pipeline.hand_net_ckpt}", f"hydra.run.dir={out}"], tiny_pipeline.root)
    res = json.loads((out / "results.json").read_text())
    trained = json.loads((Path(tiny_pipeline.hand_net_run) / "results.json").read_text())
    assert res["stage"] == "hand_net"
    assert {k: v["mean"] for k, v in res["metrics"].items()} == {k: v["mean"] for k, v in trained["metrics"].items()}


def test_k_larger_than_every_clip_is_a_clear_error(tiny_pipeline, tmp_path):
    """The entry point's ``main`` in this process: exit 2 and the message on stderr (``exit_on_user_error``; the
    command line's own error contract is run in tests/test_stages.py and test_train.py)."""
    r = run_main("train", ["+experiment=k10", *TINY, "data.k=500", "logger=csv", f"hydra.run.dir={tmp_path / 'k500'}"],
                 tiny_pipeline.root, expect_rc=2)
    assert "data.k=500" in r.stderr and "frames a window needs" in r.stderr and "Traceback" not in r.stderr


def test_a_weight_average_and_a_future_head_are_what_the_checkpoint_tests_and_eval_read(tiny_pipeline, tmp_path):
    """``++model.ema_decay`` and ``++model.future_head=true`` (one run for both, to keep the suite short), through the
    entry point (Lightning's own save order): the best checkpoint holds the average as r and the trained weights
    beside it, the two differ, and the average has seen every training step; it holds a future head whose h moved
    from h's weights while its g did not, and its loss was logged. ``eval`` of the checkpoint alone gives the run's
    test metrics, so the test ran on the average and read r's maps with the head; the loaded predictor reads r's maps
    with the head (other boxes than h gives) and the present with h."""
    import torch

    from ego_lightning.checkpoints import read, regressor_from

    root, run = tiny_pipeline.root, tmp_path / "k1_ema"
    run_main("train", ["+experiment=k1", *TINY, "scale.regressor.epochs=2", "++model.ema_decay=0.5",
                       "++model.future_head=true", "logger=csv", f"hydra.run.dir={run}"], root)
    res = json.loads((run / "results.json").read_text())
    ckpt = torch.load(res["extra"]["checkpoint"], map_location="cpu", weights_only=False)
    state = ckpt["state_dict"]
    r_keys = [k for k in state if k.startswith("predictor.regressor.")]
    assert r_keys and all(state[k].shape == state["regressor_ema.module." + k[20:]].shape for k in r_keys)
    assert any(not torch.equal(state[k], state["regressor_ema.module." + k[20:]]) for k in r_keys)
    assert int(state["regressor_ema.n_averaged"]) == ckpt["global_step"] > 0
    assert "train/future_head_loss" in "".join(p.read_text() for p in run.rglob("metrics.csv"))
    head = {k[len("predictor.future_head."):]: v for k, v in state.items() if k.startswith("predictor.future_head.")}
    h = {k[len("predictor.hand_net."):]: v for k, v in state.items() if k.startswith("predictor.hand_net.")}
    assert head.keys() == h.keys()
    moved = {k for k in head if not torch.equal(head[k], h[k])}
    p = regressor_from(read(res["extra"]["checkpoint"], expect_stage="regressor"))
    ids = {id(q) for m in p.future_head.h_modules() for q in m.parameters()}
    assert moved and moved <= {n for n, q in p.future_head.named_parameters() if id(q) in ids}
    out = tmp_path / "eval"
    run_main("eval", [f"ckpt_path={res['extra']['checkpoint']}", f"hydra.run.dir={out}"], root)
    assert _metrics(json.loads((out / "results.json").read_text())) == _metrics(res)
    assert p.future_head is not None and p.future_reader is p.future_head
    c, fh, fw = p.hand_net.feature_shape()
    window = torch.rand(1, p.k, c, fh, fw)
    with torch.no_grad():
        fhat = p.regress(window)
        future = p.predict(window)[0]
        by_h = p.detect(fhat)[0]
    assert torch.equal(future["scores"], p.detect(fhat, future=True)[0]["scores"])
    assert not (future["scores"].shape == by_h["scores"].shape and torch.equal(future["scores"], by_h["scores"]))

