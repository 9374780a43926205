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
