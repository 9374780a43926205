"""The tables command reads results.json files: one row per paper method, reruns supersede, no made-up rows."""

import json
import os

from ego_lightning import tables

KEYS = ("precision", "recall", "f_measure", "dist_all", "dist_right")


def write(path, experiment, seed, value, mtime):
    m = {k: {"mean": value, "std": 1.0, "n": 15} for k in KEYS}
    path.mkdir(parents=True)
    (path / "results.json").write_text(json.dumps({"experiment": experiment, "seed": seed, "metrics": m,
                                                   "references": {"no_motion": {"metrics": m}}}))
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


def test_cli_refuses_a_missing_folder(tmp_path, capsys):
    assert tables.main(["--outputs", str(tmp_path / "nope")]) == 2
