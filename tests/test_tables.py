"""The tables command reads results.json files: one row per paper method, reruns supersede, no made-up rows."""

import json
import os

from ego_lightning import tables

KEYS = ("precision", "recall", "f_measure", "dist_all", "dist_right")


def write(path, experiment, seed, value, mtime, reference=None):
    m = {k: {"mean": value, "std": 1.0, "n": 15} for k in KEYS}
    ref = {k: {"mean": value if reference is None else reference, "std": 1.0, "n": 15} for k in KEYS}
    path.mkdir(parents=True)
    (path / "results.json").write_text(json.dumps({"experiment": experiment, "seed": seed, "metrics": m,
                                                   "references": {"no_motion": {"metrics": ref}}}))
    os.utime(path / "results.json", (mtime, mtime))


def test_rows_average_seeds_and_reruns_supersede(tmp_path):
    write(tmp_path / "a", "k10", 0, 10.0, 100)
    write(tmp_path / "b", "k10", 0, 30.0, 200)  # a rerun of seed 0 replaces the first
    write(tmp_path / "c", "k10", 1, 40.0, 150)
    write(tmp_path / "d", "hand_net", 0, 90.0, 150)  # not a future-prediction run: no no_motion reference
    (tmp_path / "d" / "results.json").write_text(json.dumps({"experiment": "hand_net", "metrics": {}}))
    t = tables.build_tables(tables.find_results(tmp_path))["tables_i_iii"]
    assert t["Deep regressor K=10"]["f_measure"] == {"mean": 35.0, "std": 1.0, "runs": 2}
    assert t["Deep regressor K=1"] is None and t["Hands only"] is None
    text = tables.format_tables({"tables_i_iii": t})
    assert "not yet" in text and "35.00 ± 1.00" in text


def test_gain_table_signs_distances_and_counts_the_runs_that_gain(tmp_path):
    write(tmp_path / "a", "k1", 0, 50.0, 100, reference=40.0)  # F +10, but distances 10 px worse
    write(tmp_path / "b", "k1", 1, 30.0, 100, reference=40.0)  # F -10, distances 10 px better
    write(tmp_path / "c", "k5", 0, 20.0, 100, reference=60.0)
    built = tables.build_tables(tables.find_results(tmp_path))
    g = built["gain_over_no_motion"]
    assert g["Deep regressor K=1"]["f_measure"] == {"mean": 0.0, "min": -10.0, "wins": 1, "runs": 2}
    assert g["Deep regressor K=1"]["dist_all"] == {"mean": 0.0, "min": -10.0, "wins": 1, "runs": 2}
    assert (g["Deep regressor K=5"]["f_measure"]["mean"] == -40.0
            and g["Deep regressor K=5"]["dist_right"]["mean"] == 40.0)
    assert g["Deep regressor K=10"] is None
    text = tables.format_tables(built)
    assert "+40.00 [+40.00; 1/1]" in text and "Deep regressor K=10" not in text.split("Gain over")[1]


def test_cli_refuses_a_missing_folder(tmp_path, capsys):
    assert tables.main(["--outputs", str(tmp_path / "nope")]) == 2


def test_k_runs_are_compared_seed_by_seed(tmp_path):
    """K=10 against K=1 only on the seeds both ran (the same hand network and test clips); distances signed so that
    positive means K=10 is better."""
    write(tmp_path / "a", "k10", 0, 50.0, 100)
    write(tmp_path / "b", "k1", 0, 45.0, 100)
    write(tmp_path / "c", "k10", 1, 40.0, 100)
    write(tmp_path / "d", "k1", 1, 41.0, 100)
    write(tmp_path / "e", "k10", 2, 99.0, 100)  # no K=1 of seed 2: not paired
    built = tables.build_tables(tables.find_results(tmp_path))
    p = built["paired_by_seed"]["k10 vs k1"]
    assert p["f_measure"]["per_seed"] == {0: 5.0, 1: -1.0} and p["f_measure"]["wins"] == 1
    assert p["dist_all"]["per_seed"] == {0: -5.0, 1: 1.0}
    assert abs(p["f_measure"]["mean"] - 2.0) < 1e-9 and abs(p["f_measure"]["std"] - 4.242640687) < 1e-6
    assert "k5 vs k1" not in built["paired_by_seed"]
    assert "+2.00 ± 4.24 [1/2] (+5.00 -1.00)" in tables.format_tables(built)


def test_k_runs_are_compared_on_the_frames_both_predict(tmp_path):
    """The paired-frames section judges both runs of a seed on the (frame, class) pairs both predict, against the
    clips' boxes that the runs' feature cache names: a run that also finds a far-off hand is not charged for it."""
    from ego_lightning.data.formats import videos as vd

    boxes = tmp_path / "videos" / "boxes"
    boxes.mkdir(parents=True)
    vd.write_boxes(boxes / "c.csv", {f: [{"hand": "my_right", "box": [10.0, 10.0, 20.0, 20.0]},
                                         {"hand": "my_left", "box": [50.0, 10.0, 60.0, 20.0]}] for f in range(40)})
    features = tmp_path / "features"
    features.mkdir()
    (features / "FEATURES.json").write_text(json.dumps({"data_root": str(tmp_path / "videos"), "key": "t",
                                                      "clips": {"c": 40}, "feature_shape": [1, 1, 1]}))

    def run(name, experiment, frames, dx, left):
        write(tmp_path / name, experiment, 0, 50.0, 100)
        pred = tmp_path / name / "test.jsonl"
        lines = [{"clip_id": "c", "frame": f, "target_frame": f + 30, "image_size": [100, 50],
                  "method": [{"hand": "my_right", "box": [10.0 + dx, 10.0, 20.0 + dx, 20.0], "score": 0.9}]
                  + ([{"hand": "my_left", "box": [0.0, 30.0, 10.0, 40.0], "score": 0.9}] if left else []),
                  "no_motion": []} for f in frames]
        pred.write_text("".join(json.dumps(d) + "\n" for d in lines))
        res = json.loads((tmp_path / name / "results.json").read_text())
        res |= {"config": {"data": {"features_dir": str(features)}}, "extra": {"predictions": str(pred)}}
        (tmp_path / name / "results.json").write_text(json.dumps(res))

    run("a", "k10", range(9, 10), dx=2.0, left=True)   # also predicts my_left, far off: not a pair both have
    run("b", "k1", range(0, 10), dx=4.0, left=False)
    built = tables.build_tables(tables.find_results(tmp_path))
    d = built["paired_frames"]["k10 vs k1"][0]  # distances in 1280x720 px: 2 and 4 px of a 100 px wide frame
    for key in ("dist_all", "dist_right"):
        assert d[key]["n"] == 1 and abs(d[key]["a"] - 25.6) < 1e-6 and abs(d[key]["b"] - 51.2) < 1e-6
    assert "25.60 / 51.20 (1)" in tables.format_tables(built)
