"""`python -m ego_lightning.tables`: Tables I-IV from results.json files (exact cells, both spreads, the paper's
numbers, "not yet"), bad results named and left out, and `run=true` reusing or training runs through the stage
store, so a rerun trains nothing and an interrupted one resumes."""

import csv
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ego_lightning import tables
from ego_lightning.utils.errors import UserError

KEYS = ("precision", "recall", "f_measure", "dist_all", "dist_right")
FAST_OVERRIDES = ("overrides=['scale.hand_net.epochs=1','scale.regressor.epochs=1',"  # tests/_pipeline.py TINY
                  "'trainer.limit_train_batches=4','+trainer.limit_test_batches=3']")  # and a few batches


def result(experiment, seed, value, std=1.0, reference=None, scale="tiny", data_seed=0, schema=1, out="x", **cfg):
    m = {k: {"mean": value, "std": std, "n": 4} for k in KEYS}
    ref = {k: {"mean": value if reference is None else reference, "std": 1.0, "n": 4} for k in KEYS}
    return {"schema_version": schema, "experiment": experiment, "stage": "regressor", "seed": seed,
            "config": {"experiment": experiment, "seed": seed, "data_seed": data_seed, "scale": {"name": scale},
                       "paths": {"output_dir": f"/runs/{out}"},
                       "callbacks": {"model_checkpoint": {"dirpath": f"/runs/{out}/checkpoints"}}, **cfg},
            "metrics": m, "references": {"no_motion": {"metrics": ref}}}


def put(root, name, res):
    (root / name).mkdir(parents=True)
    (root / name / "results.json").write_text(json.dumps(res) if isinstance(res, dict) else res)
    return str(root / name / "results.json")


def run_false(tmp_path, *extra):
    cfg = tables.compose_tables([f"paths.root_dir={tmp_path}", f"outputs={tmp_path / 'runs'}", "run=false",
                                 "scale=tiny", "table4.run=false", *extra])
    return tables.make_tables(cfg, say=lambda s: None)


def test_cells_are_means_over_seeds_with_both_spreads_and_the_papers_numbers(tmp_path):
    runs = tmp_path / "runs"
    for seed, (v, s) in enumerate(((10.0, 1.0), (20.0, 2.0), (30.0, 3.0))):
        put(runs, f"k10_{seed}", result("k10", seed, v, std=s, reference=5.0, out=f"k10_{seed}"))
    put(runs, "k1_0", result("k1", 0, 40.0, std=4.0, reference=50.0))
    put(runs, "hand_net", {"schema_version": 1, "experiment": "hand_net", "metrics": {}})  # not a table run
    out = run_false(tmp_path, "methods=[k1,k10,hands_only]")
    assert out["warnings"] == [] and out["trained"] == []
    rows = out["tables"]["rows"]
    f = rows["Deep regressor K=10"]["cells"]["f_measure"]
    assert f == {"mean": 20.0, "std_seeds": 10.0, "std_clips": 2.0, "seeds": 3, "seeds_asked": 3, "paper": 30.90,
                 "status": "ok"}
    k1 = rows["Deep regressor K=1"]["cells"]["dist_right"]
    assert (k1["mean"], k1["std_seeds"], k1["std_clips"], k1["seeds"], k1["paper"]) == (40.0, None, 4.0, 1, 40.08)
    assert rows["Hands only"]["cells"]["precision"]["status"] == "not yet" and rows["Hands only"]["runs"] == []
    assert rows["Hand-crafted representation"]["cells"]["f_measure"]["mean"] is None  # not asked: not yet either
    ref = rows[tables.NO_MOTION]["cells"]["dist_all"]
    # per seed the mean over its runs' references (seed 0: k10's 5 and k1's 50), then over the seeds
    assert ref["mean"] == pytest.approx(((5.0 + 50.0) / 2 + 5.0 + 5.0) / 3) and ref["paper"] is None
    assert ref["seeds"] == 3 and ref["std_seeds"] == pytest.approx(12.990381, abs=1e-5)
    d = Path(tmp_path / "outputs" / "tables")
    assert {p.name for p in d.iterdir() if p.is_file()} == {f"table{i}.{e}" for i in range(1, 5) for e in (
        "md", "csv", "tex", "png")} | {"tables.json", "compute.md"}
    md = (d / "table1.md").read_text()
    assert "| Deep regressor K=10 | 20.00 ± 10.00 (± 2.00) / paper 36.58 | 20.00 ± 10.00 (± 2.00) / paper 28.78 | " \
           "20.00 ± 10.00 (± 2.00) / paper 30.90 |" in md
    assert "| Hands only | not yet / paper 4.78 | not yet / paper 5.06 | not yet / paper 4.87 |" in md
    assert "| Deep regressor K=1 | 40.00 (± 4.00) [1/3 seeds] / paper 27.04 |" in md
    assert [ln.split(" | ")[0] for ln in md.splitlines() if ln.startswith("| ") and "---" not in ln][1:] == \
        [f"| {label}" for label, _, _ in tables.PAPER_ROWS] + [f"| {tables.NO_MOTION}"]  # the paper's order
    assert "40.00 (± 4.00) [1/3 seeds] / paper 40.08" in (d / "table3.md").read_text()
    rows_csv = {r["method"]: r for r in csv.DictReader((d / "table2.csv").open())}
    assert rows_csv["Deep regressor K=10"]["dist_all_mean"] == "20.0000"
    assert rows_csv["Deep regressor K=10"]["dist_all_std_over_seeds"] == "10.0000"
    assert rows_csv["Deep regressor K=10"]["dist_all_mean_std_over_clips"] == "2.0000"
    assert rows_csv["Deep regressor K=10"]["dist_all_paper"] == "46.6600"
    assert rows_csv["Hands only"]["status"] == "not yet" and rows_csv["Hands only"]["dist_all_mean"] == ""
    tex = (d / "table1.tex").read_text()
    assert r"Deep regressor K=10 & 20.00 $\pm$ 10.00 ($\pm$ 2.00) / 36.58 &" in tex
    assert r"SSD with future annotations$^{1}$ & not yet / 27.53" in tex
    assert (d / "table1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((d / "tables.json").read_text())["rows"]["Deep regressor K=10"]["seeds"] == [0, 1, 2]


def test_bad_results_are_named_with_their_reason_and_left_out(tmp_path):
    runs = tmp_path / "runs"
    copies = [put(runs, name, result("k10", 0, 30.0, out=name)) for name in ("good", "copy")]  # one run
    key = tables.expected_key(tables.compose_run(tables.compose_tables(["scale=tiny", f"paths.root_dir={tmp_path}"]),
                                                 "k10", 1))  # the asked run's store key (nothing trains)
    keyed = {"store": {"stage": key["stage"], "key": key["key"], "versions": key["versions"]}}
    put(runs, "keyed_a", result("k10", 1, 20.0, out="a", **keyed))
    put(runs, "keyed_b", result("k10", 1, 20.0, out="b", **keyed))  # same store key: one run
    bad = {
        "old": (result("k10", 2, 999.0, schema=0), "schema_version 0"),
        "crashed": ({**result("k10", 2, 999.0), "metrics": {}}, "no metrics (a crashed or unfinished run)"),
        "partial": ({**result("k10", 2, 999.0), "metrics": {k: {"mean": 999.0} for k in KEYS[:4]}},
                    "metrics dist_right missing"),
        "other_scale": (result("k10", 2, 999.0, scale="default"), "scale 'default', asked 'tiny'"),
        "other_data": (result("k10", 2, 999.0, data_seed=7), "data_seed 7, asked 0"),
        "other_seed": (result("k10", 9, 999.0), "seed 9, asked [0, 1, 2]"),
        "stale": (result("k10", 2, 999.0, store={"stage": "regressor", "key": "bbbb",
                                                  "versions": {"videos": "world-0"}}),
                  "other data versions than the asked run's (videos = 'world-0'"),
        "torn": ("{not json", "unreadable"),
    }
    paths = {name: put(runs, name, res) for name, (res, _) in bad.items()}
    out = run_false(tmp_path, "methods=[k10]")
    for name, (_, why) in bad.items():
        hits = [w for w in out["warnings"] if w.startswith(paths[name] + ": left out")]
        assert len(hits) == 1 and why in hits[0], (name, out["warnings"])
    assert len(out["warnings"]) == len(bad)
    row = out["tables"]["rows"]["Deep regressor K=10"]
    assert row["seeds"] == [0, 1] and len(row["runs"]) == 2 and len(set(copies) & set(row["runs"])) == 1
    assert row["cells"]["f_measure"]["mean"] == 25.0 and row["cells"]["f_measure"]["seeds"] == 2
    assert "[2/3 seeds]" in (tmp_path / "outputs" / "tables" / "table1.md").read_text()


def test_a_stale_store_key_is_told_by_the_field_that_differs(tmp_path):
    """A result keyed by the store but for another config than the asked run's (run=false composes the asked run
    and computes its key, training nothing): named with the first deciding key that differs."""
    run = tables.compose_run(tables.compose_tables(["scale=tiny", f"paths.root_dir={tmp_path}"]), "k1", 0)
    key = tables.expected_key(run)
    deciding = json.loads(json.dumps(key["deciding"]))
    deciding["model"]["lr"] = 123.0
    put(tmp_path / "runs", "r", result("k1", 0, 1.0, store={"stage": "regressor", "key": "cccc",
                                                            "versions": key["versions"], "deciding": deciding}))
    put(tmp_path / "runs", "z_seed1", result("k1", 1, 2.0, store={"stage": "regressor", "key": "x"}))  # no seed-1 key
    out = run_false(tmp_path, "methods=[k1]", "seeds=[0]")
    assert len(out["warnings"]) == 2, out["warnings"]
    assert "another config than the asked run's (store key cccc" in out["warnings"][0]
    assert "model.lr = 123.0" in out["warnings"][0] and "seed 1, asked [0]" in out["warnings"][1]
    assert out["tables"]["rows"]["Deep regressor K=1"]["cells"]["f_measure"]["status"] == "not yet"


def table4_result(seed, successes, scale="tiny"):
    """A table4 results.json as the sim-rollout callback writes it: per combination the episodes' records."""
    combos = {"ssd_future_base": {"name": "Base SSD + Base control", "status": "not yet: a later baseline"}}
    metrics = {}
    for key, name, per_task in successes:
        eps = [{"task": t, "seed": 1000 + i, "success": float(i < s)} for t, (s, n) in per_task.items()
               for i in range(n)]
        summary = {f"{t}/success_rate": {"mean": s / n, "std": 0.0, "n": n} for t, (s, n) in per_task.items()}
        combos[key] = {"name": name, "metrics": summary, "episodes": eps}
        metrics.update({f"sim/{key}/{k}": v for k, v in summary.items()})
    return {"schema_version": 1, "experiment": "table4", "stage": "manipulation", "seed": seed,
            "config": {"seed": seed, "data_seed": 0, "scale": {"name": scale}, "paths": {"output_dir": f"/t{seed}"}},
            "metrics": metrics, "references": {},
            "extra": {"sim_rollout": {"tasks": ["push_trivet", "clear_table"], "combinations": combos}}}


def test_table4_pools_episodes_with_wilson_intervals_beside_the_user_study(tmp_path):
    runs = tmp_path / "runs"
    put(runs, "t0", table4_result(0, [("ours_ours", "Ours", {"push_trivet": (2, 2), "clear_table": (0, 2)}),
                                      ("oracle_hold", "Oracle perception + hold still",
                                       {"push_trivet": (0, 2), "clear_table": (0, 2)})]))
    put(runs, "t1", table4_result(1, [("ours_ours", "Ours", {"push_trivet": (1, 2), "clear_table": (0, 2)}),
                                      ("oracle_hold", "Oracle perception + hold still",
                                       {"push_trivet": (0, 2), "clear_table": (0, 2)})]))
    put(runs, "t9", table4_result(1, [("ours_ours", "Ours", {"push_trivet": (2, 2)})], scale="default"))
    out = run_false(tmp_path, "methods=[k10]", "table4.run=true", "table4.seeds=[0,1,2]")
    assert len(out["warnings"]) == 1 and "t9/results.json: left out, scale 'default'" in out["warnings"][0]
    t4 = out["tables"]["table4"]
    ours = t4["rows"]["Ours"]
    assert ours["paper"] == 3.29 and ours["seeds"] == 2 and not ours["reference"]
    push = ours["tasks"]["push_trivet"]
    lo, hi = push["wilson"]
    assert (push["successes"], push["episodes"], push["rate"]) == (3, 4, 0.75)
    assert math.isclose(lo, 0.3006418, abs_tol=1e-6) and math.isclose(hi, 0.9544127, abs_tol=1e-6)
    assert math.isclose(push["rate_std_seeds"], math.sqrt(0.125))
    assert t4["rows"]["Base SSD + Base control"]["status"] == "not yet: a later baseline"
    assert t4["rows"]["Our perception + Base control"]["status"] == "not yet"
    assert t4["rows"]["Oracle perception + hold still"]["reference"]
    md = (tmp_path / "outputs" / "tables" / "table4.md").read_text().splitlines()
    body = [ln for ln in md if ln.startswith("| ") and "---" not in ln]
    assert body[1:5] == ["| Base SSD + Base control | not yet: a later baseline | not yet: a later baseline | 1.72 |",
                         "| Base SSD + Our control | not yet | not yet | 1.92 |",
                         "| Our perception + Base control | not yet | not yet | 2.29 |",
                         "| Ours | 0.75 (3/4; 95% CI 0.30–0.95) [2/3 seeds] | 0.00 (0/4; 95% CI 0.00–0.49) "
                         "[2/3 seeds] | 3.29 |"]
    assert body[5].startswith("| *references*") and body[6].startswith("| Oracle perception + hold still | 0.00")
    rows_csv = {r["combination"]: r for r in csv.DictReader((tmp_path / "outputs" / "tables" / "table4.csv").open())}
    assert rows_csv["Ours"]["push_trivet_successes"] == "3" and rows_csv["Ours"]["push_trivet_wilson_lo"] == "0.3006"


def test_an_unknown_experiment_is_named_before_anything_trains(tmp_path, monkeypatch):
    import ego_lightning.train as train_mod

    monkeypatch.setattr(train_mod, "train", lambda *a, **k: pytest.fail("nothing may train"))
    cfg = tables.compose_tables([f"paths.root_dir={tmp_path}", "scale=tiny", "methods=[k1,nope,k10]"])
    with pytest.raises(UserError, match=r"unknown experiment\(s\) nope .*known: .*k1, k10"):
        tables.make_tables(cfg)
    cfg = tables.compose_tables([f"paths.root_dir={tmp_path}", "scale=tiny", "methods=[k1]", "table4.experiment=t5"])
    with pytest.raises(UserError, match="unknown experiment.*t5"):
        tables.make_tables(cfg)
    assert not (tmp_path / "outputs").exists()


def test_rerun_trains_nothing_and_an_interrupted_run_resumes(tiny_pipeline, tmp_path, monkeypatch):
    """`tables scale=tiny seeds=[0] methods=[k1,k5] table4.run=false` (few batches) on the session's tiny pipeline:
    its hand network is reused from the store, K=1 trains, K=5 crashes mid-training (a run dir without
    STAGE.json); the same command then trains only K=5, and a third run trains nothing and leaves the store as it
    was."""
    import ego_lightning.train as train_mod
    from ego_lightning.utils import stages as store

    real = train_mod.train
    root, stages = tiny_pipeline.root, tiny_pipeline.root / "outputs" / "stages"
    cfg = tables.compose_tables([f"paths.root_dir={root}", f"tables_dir={tmp_path / 'tables'}", "scale=tiny",
                                 "seeds=[0]", "methods=[k1,k5]", "table4.run=false", "jobs=1", FAST_OVERRIDES])
    lines: list[str] = []

    def crash_k5(run_cfg):
        if run_cfg.experiment == "k5":
            Path(run_cfg.paths.output_dir, "checkpoints").mkdir(parents=True)
            Path(run_cfg.paths.output_dir, "checkpoints", "last.ckpt").write_text("half a checkpoint")
            raise RuntimeError("simulated crash")
        return real(run_cfg)

    monkeypatch.setattr(train_mod, "train", crash_k5)
    with pytest.raises(RuntimeError, match="simulated crash"):
        tables.make_tables(cfg, say=lines.append)
    assert lines[0].startswith(f"k1 seed 0 <- hand_net (hand_net): reused {tiny_pipeline.hand_net_run} (")
    assert lines[1].startswith("k1 seed 0: ran in ") and len(lines) == 2
    keys = {m: tables.expected_key(tables.compose_run(cfg, m, 0))["key"] for m in ("k1", "k5")}
    k1_dir, k5_dir = (store.stage_dir(stages, "regressor", keys[m]) for m in ("k1", "k5"))
    assert store.lookup(stages, "regressor", keys["k1"]) is not None and lines[1].endswith(str(k1_dir))
    assert (k5_dir / "checkpoints" / "last.ckpt").is_file() and store.lookup(stages, "regressor", keys["k5"]) is None

    lines.clear()
    monkeypatch.setattr(train_mod, "train", real)
    out = tables.make_tables(cfg, say=lines.append)
    assert [ln.split(":")[0] for ln in lines] == ["k1 seed 0 <- hand_net (hand_net)", "k1 seed 0", "k5 seed 0"]
    assert ": reused " in lines[0] and lines[1].startswith(f"k1 seed 0: reused {k1_dir} (")
    assert lines[2].startswith("k5 seed 0: ran in ") and out["trained"] == [f"regressor:{keys['k5']}"]
    last = k5_dir / "checkpoints" / "last.ckpt"
    assert store.lookup(stages, "regressor", keys["k5"]) is not None
    assert not (last.is_file() and last.read_bytes() == b"half a checkpoint")  # the crashed run was redone
    stage_files = {str(p): p.read_bytes() for p in stages.rglob("STAGE.json")}

    lines.clear()
    monkeypatch.setattr(train_mod, "train", lambda *a, **k: pytest.fail("a rerun must not train"))
    out = tables.make_tables(cfg, say=lines.append)
    assert out["trained"] == [] and out["warnings"] == []
    assert len(lines) == 3 and all(": reused " in ln for ln in lines)
    assert {str(p): p.read_bytes() for p in stages.rglob("STAGE.json")} == stage_files
    rows = out["tables"]["rows"]
    for label, res in (("Deep regressor K=1", json.loads((k1_dir / "results.json").read_text())),
                       ("Deep regressor K=5", json.loads((k5_dir / "results.json").read_text()))):
        c = rows[label]["cells"]["dist_all"]
        assert c["seeds"] == 1 and c["mean"] == res["metrics"]["dist_all"]["mean"]
        assert c["std_clips"] == res["metrics"]["dist_all"]["std"]
    # table{1..4}.{md,csv,tex,png}, tables.json and compute.md
    assert (tmp_path / "tables" / "table3.md").is_file() and len(out["files"]) == 4 * 4 + 2
    assert set(out["tables"]["paired_by_seed"]) == {"k5 vs k1"} and rows["Deep regressor K=10"]["runs"] == []


def test_two_jobs_train_two_runs_at_once_and_a_rerun_starts_no_process(tiny_pipeline, tmp_path, monkeypatch):
    """`tables jobs=2` on the session's tiny pipeline (a learning rate of their own, so K=1 and K=5 are new runs):
    both train in job processes of cpus // 2 threads beside each other, each reusing the stored hand network, their
    output in the jobs' logs; the cells are their results; a rerun reuses both without starting a process."""
    import concurrent.futures
    import os

    from ego_lightning.utils import stages as store

    root, stages = tiny_pipeline.root, tiny_pipeline.root / "outputs" / "stages"
    fast = FAST_OVERRIDES[:-1] + ",'model.optimizer.lr=0.0007']"
    cfg = tables.compose_tables([f"paths.root_dir={root}", f"tables_dir={tmp_path / 'tables'}", "scale=tiny",
                                 "seeds=[0]", "methods=[k1,k5]", "table4.run=false", "jobs=2", fast])
    lines: list[str] = []
    out = tables.make_tables(cfg, say=lines.append)
    threads = max(1, len(os.sched_getaffinity(0)) // 2)
    assert lines[0] == (f"tables: 2 runs to train, 2 at a time, {threads} torch thread(s) each; logs in "
                        f"{tmp_path / 'tables' / 'logs' / 'jobs'}")
    keys = {m: tables.expected_key(tables.compose_run(cfg, m, 0))["key"] for m in ("k1", "k5")}
    assert sorted(out["trained"]) == sorted(f"regressor:{k}" for k in keys.values()) and out["warnings"] == []
    assert {ln.split(":")[0] for ln in lines[1:] if ": ran in " in ln} == {"k1 seed 0", "k5 seed 0"}
    assert sum(f"reused {tiny_pipeline.hand_net_run}" in ln for ln in lines) == 2  # each job found it stored
    for m in ("k1", "k5"):
        run_dir = store.stage_dir(stages, "regressor", keys[m])
        res = json.loads((run_dir / "results.json").read_text())
        assert res["timing"]["torch_threads"] == threads
        cell = out["tables"]["rows"][f"Deep regressor K={m[1:]}"]["cells"]["f_measure"]
        assert cell["seeds"] == 1 and cell["mean"] == res["metrics"]["f_measure"]["mean"]
        log_text = (tmp_path / "tables" / "logs" / "jobs" / f"{m}_seed_0.log").read_text()
        assert "stage store: no finished regressor run" in log_text

    def no_process(*a, **k):
        raise AssertionError("a rerun must not start a job process")

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", no_process)
    lines.clear()
    out = tables.make_tables(cfg, say=lines.append)
    assert out["trained"] == [] and all(": reused " in ln for ln in lines)  # the hand network's line once
    assert [ln.split(":")[0] for ln in lines] == ["k1 seed 0 <- hand_net (hand_net)", "k1 seed 0", "k5 seed 0"]


def built_from(*results):
    """build_tables on hand-made results (by experiment, each with its ``_path``), without reading files."""
    runs = {}
    for i, r in enumerate(results):
        runs.setdefault(r["experiment"], []).append({**r, "_path": f"/runs/{i}/results.json"})
    return tables.build_tables(runs, 3)


def test_gain_table_signs_distances_and_counts_the_runs_that_gain():
    built = built_from(result("k1", 0, 50.0, reference=40.0),  # F +10, but distances 10 px worse
                       result("k1", 1, 30.0, reference=40.0),  # F -10, distances 10 px better
                       result("k5", 0, 20.0, reference=60.0))
    g = built["gain_over_no_motion"]
    assert g["Deep regressor K=1"]["f_measure"] == {"mean": 0.0, "min": -10.0, "wins": 1, "runs": 2}
    assert g["Deep regressor K=1"]["dist_all"] == {"mean": 0.0, "min": -10.0, "wins": 1, "runs": 2}
    assert (g["Deep regressor K=5"]["f_measure"]["mean"] == -40.0
            and g["Deep regressor K=5"]["dist_right"]["mean"] == 40.0)
    assert g["Deep regressor K=10"] is None
    text = tables.format_tables(built)
    assert "+40.00 [+40.00; 1/1]" in text and "Deep regressor K=10" not in text.split("Gain over")[1]


def test_k_runs_are_compared_seed_by_seed():
    """K=10 against K=1 only on the seeds both ran (the same hand network and test clips); distances signed so that
    positive means K=10 is better."""
    built = built_from(result("k10", 0, 50.0), result("k1", 0, 45.0), result("k10", 1, 40.0), result("k1", 1, 41.0),
                       result("k10", 2, 99.0))  # no K=1 of seed 2: not paired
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
        pred = tmp_path / f"{name}.jsonl"
        lines = [{"clip_id": "c", "frame": f, "target_frame": f + 30, "image_size": [100, 50],
                  "method": [{"hand": "my_right", "box": [10.0 + dx, 10.0, 20.0 + dx, 20.0], "score": 0.9}]
                  + ([{"hand": "my_left", "box": [0.0, 30.0, 10.0, 40.0], "score": 0.9}] if left else []),
                  "no_motion": []} for f in frames]
        pred.write_text("".join(json.dumps(d) + "\n" for d in lines))
        res = result(experiment, 0, 50.0)
        res["config"]["data"] = {"features_dir": str(features)}
        return res | {"extra": {"predictions": str(pred)}}

    built = built_from(run("a", "k10", range(9, 10), dx=2.0, left=True),  # also predicts my_left, far off
                       run("b", "k1", range(0, 10), dx=4.0, left=False))
    d = built["paired_frames"]["k10 vs k1"][0]  # distances in 1280x720 px: 2 and 4 px of a 100 px wide frame
    for key in ("dist_all", "dist_right"):
        assert d[key]["n"] == 1 and abs(d[key]["a"] - 25.6) < 1e-6 and abs(d[key]["b"] - 51.2) < 1e-6
    assert "25.60 / 51.20 (1)" in tables.format_tables(built)
    # runs tested on other frames (e.g. limit_test_batches) are not paired, and nothing fails
    built = built_from(run("a", "k10", range(9, 12), dx=2.0, left=True), run("b", "k1", range(0, 10), dx=4.0,
                                                                              left=False))
    assert built["paired_frames"] == {}


def test_a_method_outside_the_papers_rows_gets_its_own_row(tmp_path):
    put(tmp_path / "runs", "v", result("hand_net_future2_scratch", 0, 12.0))
    out = run_false(tmp_path, "methods=[hand_net_future2_scratch]", "seeds=[0]")
    row = out["tables"]["rows"]["hand_net_future2_scratch"]
    assert row["cells"]["f_measure"]["mean"] == 12.0 and row["cells"]["f_measure"]["paper"] is None
    assert list(out["tables"]["rows"])[-2:] == ["hand_net_future2_scratch", tables.NO_MOTION]
    md = (tmp_path / "outputs" / "tables" / "table1.md").read_text()
    assert "| hand_net_future2_scratch | 12.00 (± 1.00) |" in md


def test_compute_counts_each_stage_once_without_the_upstream_it_trained(tmp_path):
    """compute.md: a run's own time is its wall time less the upstream stages it trained on the way (those count as
    runs of their own, each once however many runs share them), and the shares sum their experiments."""
    runs = tmp_path / "runs"
    hand = put(tmp_path / "stages", "hand_net0", {"experiment": "hand_net", "seed": 0,
                                                  "timing": {"wall_s": 600.0}})
    # k1 trained the hand network first (its 600 s are inside its wall time); k10 reused it
    put(runs, "k1_0", {**result("k1", 0, 1.0), "timing": {"wall_s": 900.0, "hand_net_s": 600.0},
                       "upstream": {"hand_net": {"source": "trained", "results": hand}}})
    put(runs, "k10_0", {**result("k10", 0, 2.0, out="k10"), "timing": {"wall_s": 420.0, "hand_net_s": 0.0},
                        "upstream": {"hand_net": {"source": "stage_store", "results": hand}}})
    out = run_false(tmp_path, "methods=[k1,k10]", "seeds=[0]")
    comp = out["tables"]["compute"]
    assert {e: (c["runs"], c["seconds"]) for e, c in comp["experiments"].items()} == {
        "hand_net": (1, 600.0), "k1": (1, 300.0), "k10": (1, 420.0)}
    assert comp["shares"]["K sweep"]["minutes"] == pytest.approx((600 + 300 + 420) / 60)
    assert comp["shares"]["K sweep"]["budget_minutes"] == 60
    assert "| K sweep | hand_net, k1, k5, k10 | 3 | 22.0 | 60 |" in (tmp_path / "outputs/tables/compute.md").read_text()


def test_chart_labels_are_not_cut_at_the_image_edge(tmp_path):
    """A long group label (Table IV's "No-motion perception + Our control") is written whole: the image grows to
    hold it, so its bottom rows stay blank."""
    from PIL import Image

    groups = ["No-motion perception + Our control", "Ours"]
    path = tmp_path / "chart.png"
    tables.bar_panels(path, "t", [{"title": "p", "groups": groups,
                                   "series": [{"name": "ours", "colour": (31, 119, 180), "values": [0.5, 1.0]}]}])
    img = Image.open(path).convert("L")
    w, h = img.size
    assert min(img.crop((0, h - 4, w, h)).getdata()) == 255  # nothing drawn in the last rows
    assert h > 440  # taller than the fixed 440 px that cut this label


PARENT = """
import os, sys, time
from concurrent.futures import ProcessPoolExecutor
import multiprocessing
from ego_lightning.utils.run import job_process_init
if __name__ == "__main__":
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"), initializer=job_process_init,
                             initargs=(1,)) as pool:
        print(pool.submit(os.getpid).result(), flush=True)
        pool.submit(time.sleep, 120).result()
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_job_ends_when_tables_is_killed(tmp_path):
    """A ``tables`` killed mid-run (SIGKILL: no handler of ours runs) leaves no job process training on."""
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        job = int(parent.stdout.readline())
        assert _running(job)
        parent.kill()
        parent.wait(30)
        deadline = time.time() + 30
        while _running(job) and time.time() < deadline:
            time.sleep(0.2)
        assert not _running(job), f"job process {job} outlived its tables parent"
    finally:
        parent.kill()


def _running(pid: int) -> bool:
    """``pid`` exists and is not a zombie (an ended child that nobody has reaped yet)."""
    status = Path(f"/proc/{pid}/status")
    try:
        return "\nState:\tZ" not in status.read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_job_whose_parent_ended_before_it_started_ends_at_once():
    """The death signal is asked for when a job starts: a parent that ended before then sends nothing, and the job,
    reparented, would train on alone. It compares its parent with the pid that started it and ends."""
    code = ("import time; from ego_lightning.utils.run import job_process_init; "
            "job_process_init(1, parent=1); time.sleep(60)")  # pid 1 is not this process's parent
    t0 = time.time()
    done = subprocess.run([sys.executable, "-c", code], timeout=60)
    assert done.returncode == -signal.SIGTERM and time.time() - t0 < 30
    ok = subprocess.run([sys.executable, "-c", "import os; from ego_lightning.utils.run import job_process_init; "
                         "job_process_init(1, parent=os.getppid()); print('ran')"], capture_output=True, text=True,
                        timeout=60)
    assert ok.returncode == 0 and ok.stdout.strip() == "ran"
