"""`+experiment=k10 scale=tiny` from nothing to results.json: data, hand network (stage store), features, r, test.

A second run with another K reuses the hand network and the feature cache instead of rebuilding them.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

from ego_lightning.classes import HAND_CLASSES
from ego_lightning.evaluation.metrics import METRIC_KEYS
from ego_lightning.evaluation.predictions import read_predictions, recompute_metrics
from ego_lightning.utils.run import RESULT_KEYS

ROOT = Path(__file__).resolve().parent.parent
SMALL = ["scale=tiny", "scale.hand_net_epochs=1", "scale.regressor_epochs=1", "logger=tensorboard"]


def _run(args, tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # idle OpenMP threads yield: a shared CPU stays usable
    r = subprocess.run([sys.executable, "-m", "ego_lightning.train", *args, *SMALL,
                        f"paths.data_dir={tmp_path / 'data'}", f"paths.outputs_dir={tmp_path / 'outputs'}"],
                       check=False, cwd=ROOT, capture_output=True, text=True,
                       timeout=300, env=env)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-4000:])
    return r


def test_k10_chains_from_nothing_to_results_and_k1_reuses_the_upstream(tmp_path):
    run = tmp_path / "k10"
    r = _run(["+experiment=k10", f"hydra.run.dir={run}"], tmp_path)
    res = json.loads((run / "results.json").read_text())
    assert set(RESULT_KEYS) <= set(res)
    assert res["stage"] == "regressor" and res["experiment"] == "k10"
    for block in (res["metrics"], res["references"]["no_motion"]["metrics"]):
        assert set(METRIC_KEYS) <= set(block)
        assert block["f_measure"]["n"] == 4  # the tiny scale's 4 test clips
    assert set(res["metrics_per_class"]) == set(HAND_CLASSES)
    hn = res["upstream"]["hand_net"]
    assert hn["source"] == "trained" and Path(hn["ckpt"]).is_file()
    assert Path(hn["run_dir"]).parent.parent == tmp_path / "outputs" / "stages"
    assert (Path(hn["run_dir"]) / "results.json").is_file()
    assert res["upstream"]["feature_cache"]["reused"] is False
    for key in ("wall_s", "hand_net_s", "feature_cache_s", "train_s", "test_s"):
        assert res["timing"][key] > 0, key
    # the printed table and the exact boxes the metrics counted
    assert "regressor K=10" in r.stdout and "no motion" in r.stdout
    lines = read_predictions(run / "predictions" / "test.jsonl")
    assert len(lines) == res["extra"]["n_frames"] and all(d["target_frame"] == d["frame"] + 30 for d in lines)
    from ego_lightning.data.videos import InteractionVideos

    videos = InteractionVideos(next((tmp_path / "data" / "synthetic").glob("videos-*/videos")))
    boxes = {c: videos.boxes(c) for c in {d["clip_id"] for d in lines}}
    again = recompute_metrics(run / "predictions" / "test.jsonl", lambda c, f: boxes[c].get(f, []))
    assert again["method"]["metrics"]["f_measure"]["mean"] == res["metrics"]["f_measure"]["mean"]
    assert again["no_motion"]["metrics"]["dist_all"]["n"] == res["references"]["no_motion"]["metrics"]["dist_all"]["n"]
    assert (run / "figures" / "future_boxes.png").stat().st_size > 1000
    assert list((run / "tensorboard").glob("events.*"))
    # the regressor checkpoint alone predicts
    from ego_lightning.modules.regressor import load_regressor

    m = load_regressor(res["extra"]["checkpoint"])
    assert m.k == 10 and m.hparams.hand_net_config["ckpt"] == hn["ckpt"]

    run1 = tmp_path / "k1"
    _run(["+experiment=k1", f"hydra.run.dir={run1}"], tmp_path)
    res1 = json.loads((run1 / "results.json").read_text())
    assert res1["upstream"]["hand_net"]["source"] == "stage_store"
    assert res1["upstream"]["hand_net"]["ckpt"] == hn["ckpt"]
    assert res1["upstream"]["feature_cache"] == {**res["upstream"]["feature_cache"], "reused": True}
    assert res1["timing"]["hand_net_s"] == 0 and res1["timing"]["feature_cache_s"] == 0
