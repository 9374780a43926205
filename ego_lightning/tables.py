"""``python -m ego_lightning.tables [scale=default] [seeds=[0,1,2]] [methods=[...]] [run=true] [overrides=[...]]`` —
the paper's Tables I–IV, from runs it reuses or trains (``conf/tables.yaml``).

``run=true``: for every method × seed (then ``table4.experiment`` × ``table4.seeds``) the run config is composed as
``python -m ego_lightning.train +experiment=M seed=S scale=X data_seed=D <overrides>`` would compose it, and the
run is reused or trained in-process (:func:`ego_lightning.train.train`), its upstream stages (the hand network, the
table4 perception) first. Whether a run is finished is the stage store's answer for the run's store key
(:func:`ego_lightning.pipeline.store_key`: the run's deciding config, its data versions and its upstream's key),
never a file date: runs register themselves in the store when they finish (``STAGE.json``, written last), so an
interrupted ``tables`` reruns only what has no record. A run that trains nothing (``train=false``) lives in
``<tables_dir>/runs/<scale>/<experiment>/seed<S>`` and counts as finished when its ``results.json`` holds that
store key. One line per stage ran or reused, with its wall time.

``run=false``: only reads every ``results.json`` under ``outputs``.

Either way the results are checked before they count (:func:`check_result`): an older ``schema_version``, a
crashed or unfinished run (no metrics, missing keys), another scale, data seed or seed than asked, or (when the
asked run config composes) another store key than the asked run's is named by path with its reason and left out;
two results with the same store key (the resolved config without paths) are one run. Then
``<tables_dir>/table{1,2,3,4}.{md,csv,tex,png}`` (SPEC §6's layout; the paper's number beside ours in every cell;
the PNG bar charts are drawn with Pillow) and ``tables.json`` are written atomically, and the text tables printed
with two analyses of Tables I–III: each method's gain over the no-motion reference of the same runs, and the K
experiments paired by seed (their metrics' differences, then their distances on the (frame, class) pairs both runs
predict, from their ``predictions/test.jsonl``; SPEC §5's distances count each run on its own pairs).

Per Tables I–III cell: the mean over seeds of each run's per-clip mean, ± the std over seeds, (± the mean over
runs of the std over test clips, the ± of the paper's cells), ``[n/N seeds]`` when fewer seeds than asked, and
the paper's number; a method without runs says "not yet". Table IV: per combination and task, the success rate
(successes / episodes pooled over the table4 runs) with its 95 % Wilson interval, the paper's user-study score
beside the paper's four rows, the references (oracle, hold still, ...) under them. An experiment of ``methods``
outside the paper's rows gets a row of its own (no paper number).
"""

from __future__ import annotations

import copy
import csv
import functools
import io
import json
import logging
import math
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf, open_dict

from ego_lightning.config import CONF_DIR, set_project_root
from ego_lightning.utils.errors import UserError
from ego_lightning.utils.run import job_process_init

log = logging.getLogger("ego_lightning.tables")

# ----------------------------------------------------------------------------------------------- the paper
KEYS = ("precision", "recall", "f_measure", "dist_all", "dist_right")
PAPER_ROWS = (  # (row label, experiment, the paper's P, R, F, dist all, dist right: SPEC §6)
    ("Hand-crafted representation", "hand_crafted", (0.30, 0.15, 0.20, 143.85, 121.48)),
    ("Hands only", "hands_only", (4.78, 5.06, 4.87, 247.88, 264.52)),
    ("SSD with future annotations¹", "ssd_future1", (27.53, 9.09, 13.23, 58.58, 48.63)),
    ("SSD with future annotations²", "ssd_future2", (29.21, 7.92, 12.10, 79.95, 71.36)),
    ("Deep regressor K=1", "k1", (27.04, 21.71, 23.45, 51.31, 40.08)),
    ("Deep regressor K=5", "k5", (29.97, 23.89, 25.40, 51.41, 40.46)),
    ("Deep regressor K=10", "k10", (36.58, 28.78, 30.90, 46.66, 36.78)),
)
NO_MOTION = "No-motion reference"
TABLES = {  # file stem -> (title, metrics as columns)
    "table1": ("Table I: future hand locations, precision / recall / F-measure (%)", ("precision", "recall",
                                                                                     "f_measure")),
    "table2": ("Table II: mean pixel distance of future hand locations, all hands (1280x720 px)", ("dist_all",)),
    "table3": ("Table III: mean pixel distance of the future right hand of the camera wearer (my_right, px)",
               ("dist_right",)),
}
COLUMN = {"precision": "Precision", "recall": "Recall", "f_measure": "F-measure", "dist_all": "Distance (all)",
          "dist_right": "Distance (my right)"}
TABLE4_PAPER = {"Base SSD + Base control": 1.72, "Base SSD + Our control": 1.92,
                "Our perception + Base control": 2.29, "Ours": 3.29}
"""Table IV of the paper: user-study scores (1-5, average) of its four combinations (SPEC §6)."""
GAIN_KEYS = {"f_measure": 1.0, "dist_all": -1.0, "dist_right": -1.0}
"""Metrics of the gain table and their sign: a gain is always "better than no motion" when positive."""
PAIRED = (("k10", "k1"), ("k5", "k1"), ("k10", "k5"))
"""Experiments compared seed by seed: a seed's runs share the hand network, the data and the test clips."""
WILSON_Z = 1.959963984540054


# ----------------------------------------------------------------------------------------------- reading
def find_results(outputs: str | Path, skip: Sequence[str | Path] = ()) -> tuple[list[dict], list[str]]:
    """Every readable ``results.json`` under ``outputs`` (not under ``skip``) with ``"_path"``, and one warning per
    unreadable file."""
    skip = [Path(s).resolve() for s in skip]
    out, warnings = [], []
    for p in sorted(Path(outputs).rglob("results.json")):
        if any(p.resolve().is_relative_to(s) for s in skip):
            continue
        res, why = read_result(p)
        if res is None:
            warnings.append(f"{p}: left out, {why}")
        else:
            out.append(res)
    return out, warnings


def read_result(path: str | Path) -> tuple[dict | None, str | None]:
    try:
        res = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        return None, f"unreadable ({type(e).__name__}: {e})"
    if not isinstance(res, dict):
        return None, "not a results object"
    res["_path"] = str(path)
    return res, None


def _sel(d: Any, *keys: str) -> Any:
    for k in keys:
        d = d.get(k) if isinstance(d, Mapping) else None
    return d


def is_table4(res: Mapping) -> bool:
    return bool(_sel(res, "extra", "sim_rollout", "combinations")) or any(
        str(k).startswith("sim/") for k in (res.get("metrics") or {}))


def _first_difference(a: Any, b: Any, path: str = "") -> str | None:
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        for k in sorted(set(a) | set(b), key=str):
            d = _first_difference(a.get(k), b.get(k), f"{path}.{k}" if path else str(k))
            if d:
                return d
        return None
    return None if a == b else f"{path or '.'} = {a!r}, asked {b!r}"


def check_result(res: Mapping, spec: Mapping, expected: Mapping | None = None) -> str | None:
    """Why ``res`` (one results.json) cannot count for the asked tables, or None when it can.

    ``spec``: ``{"scale", "data_seed", "seeds"}`` asked for this experiment; ``expected``: the asked run's
    :func:`ego_lightning.pipeline.store_key` (None: not known, e.g. the experiment does not compose)."""
    from ego_lightning.utils.run import SCHEMA_VERSION

    if res.get("schema_version") != SCHEMA_VERSION:
        return f"schema_version {res.get('schema_version')!r}, this ego_lightning reads {SCHEMA_VERSION}"
    metrics = res.get("metrics")
    if not isinstance(metrics, Mapping) or not metrics:
        return "no metrics (a crashed or unfinished run)"
    if is_table4(res):
        if not any(str(k).endswith("/success_rate") for k in metrics):
            return "no sim-rollout success rates (a crashed or unfinished run)"
    else:
        missing = [k for k in KEYS if not isinstance(metrics.get(k), Mapping) or "mean" not in metrics[k]]
        if missing:
            return f"metrics {', '.join(missing)} missing (a crashed or unfinished run)"
    cfg = res.get("config") or {}
    scale = _sel(cfg, "scale", "name")
    if scale != spec["scale"]:
        return f"scale {scale!r}, asked {spec['scale']!r}"
    if cfg.get("data_seed") != spec["data_seed"]:
        return f"data_seed {cfg.get('data_seed')!r}, asked {spec['data_seed']!r}"
    if res.get("seed") not in spec["seeds"]:
        return f"seed {res.get('seed')!r}, asked {list(spec['seeds'])}"
    got = cfg.get("store") or {}
    if expected is not None and got.get("key") and got["key"] != expected["key"]:
        versions = _first_difference(got.get("versions"), expected.get("versions"))
        if versions:
            return f"other data versions than the asked run's ({versions})"
        diff = _first_difference(got.get("deciding"), expected.get("deciding"))
        return f"another config than the asked run's (store key {got['key']}, asked {expected['key']}: {diff})"
    return None


def identity(res: Mapping) -> str:
    """What makes two results one run: the store key of its config (the resolved config without paths, with
    its data versions and upstream key), else a hash of its config without paths."""
    from ego_lightning.pipeline import IGNORED_KEYS
    from ego_lightning.utils.hashing import config_hash, strip_keys

    cfg = dict(res.get("config") or {})
    key = _sel(cfg, "store", "key")
    if key:
        return f"{_sel(cfg, 'store', 'stage')}:{key}"
    out_dir = str(_sel(cfg, "paths", "output_dir") or "\0")

    def scrub(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {k: scrub(x) for k, x in v.items()}
        if isinstance(v, list):
            return [scrub(x) for x in v]
        return v.replace(out_dir, "<run>") if isinstance(v, str) else v

    cfg.pop("paths", None)
    return "config:" + config_hash(strip_keys(scrub(cfg), IGNORED_KEYS | {"hydra"}))


def collect(results: Sequence[Mapping], specs: Mapping[str, Mapping],
            expected: Mapping[tuple[str, Any], Mapping] | None = None,
            preferred: Sequence[str] = ()) -> tuple[dict[str, list[dict]], list[str]]:
    """The results that count, by experiment (one run per seed), and one warning per result left out.

    ``specs``: experiment -> what :func:`check_result` checks (results of other experiments are not table runs:
    ignored silently); ``expected``: (experiment, seed) -> the asked run's store key; ``preferred``: result paths
    that win a tie (the stage store's runs)."""
    warnings: list[str] = []
    by_id: dict[str, dict] = {}
    pref = {str(Path(p).resolve()) for p in preferred}
    rank = sorted(results, key=lambda r: (str(Path(r["_path"]).resolve()) not in pref, r["_path"]))
    for res in rank:
        exp = res.get("experiment")
        if exp not in specs:
            continue
        why = check_result(res, specs[exp], (expected or {}).get((exp, res.get("seed"))))
        if why:
            warnings.append(f"{res['_path']}: left out, {why}")
            continue
        ident = identity(res)
        if ident in by_id:  # the same run twice (a copy, or a store run and its registered dir)
            continue
        by_id[ident] = dict(res)
    runs: dict[str, list[dict]] = defaultdict(list)
    seen: dict[tuple, dict] = {}
    for res in by_id.values():
        slot = (res.get("experiment"), res.get("seed"))
        if slot in seen:
            warnings.append(f"{res['_path']}: left out, another {slot[0]} run of seed {slot[1]} with a different "
                            f"config counts ({seen[slot]['_path']})")
            continue
        seen[slot] = res
        runs[slot[0]].append(res)
    return {e: sorted(rs, key=lambda r: str(r.get("seed"))) for e, rs in runs.items()}, warnings


# ----------------------------------------------------------------------------------------------- compute
def own_seconds(res: Mapping) -> float | None:
    """A run's recorded wall time without the upstream stages it trained first (``timing.<name>_s`` of each
    ``upstream.<name>`` whose source is "trained"; they count as runs of their own). Shared work done on the way
    (a feature cache, detection logs) stays with the run that did it. None without ``timing.wall_s``."""
    timing = res.get("timing") or {}
    wall = timing.get("wall_s")
    if not _finite(wall):
        return None
    trained = [name for name, up in (res.get("upstream") or {}).items()
               if isinstance(up, Mapping) and up.get("source") == "trained"]
    return max(0.0, float(wall) - sum(float(timing.get(f"{name}_s") or 0.0) for name in trained))


def _upstream_results(res: Mapping) -> Iterator[dict]:
    for up in (res.get("upstream") or {}).values():
        path = up.get("results") if isinstance(up, Mapping) else None
        if path and Path(str(path)).is_file():
            got, _ = read_result(path)
            if got is not None:
                yield got


def compute(runs: Mapping[str, Sequence[Mapping]], budgets: Mapping[str, Mapping] | None = None) -> dict:
    """The recorded compute of the tables' runs and of every upstream stage behind them (each once, by path):
    ``{"experiments": exp -> {"runs", "seeds", "seconds"}, "shares": share -> {"minutes", "budget_minutes",
    "experiments", "runs"}}``. ``budgets``: share name -> ``{"minutes", "experiments"}`` (``conf/tables.yaml``).
    The times are as recorded by each run (``timing.wall_s``), on whatever machine and load it ran."""
    seen: dict[str, dict] = {}
    todo = [r for rs in runs.values() for r in rs]
    while todo:
        res = todo.pop()
        path = str(Path(str(res.get("_path", ""))).resolve())
        if path in seen:
            continue
        seen[path] = res
        todo.extend(_upstream_results(res))
    exps: dict[str, dict] = {}
    for res in sorted(seen.values(), key=lambda r: (str(r.get("experiment")), str(r.get("seed")))):
        sec = own_seconds(res)
        e = exps.setdefault(str(res.get("experiment")), {"runs": 0, "seeds": [], "seconds": 0.0, "untimed": 0})
        e["runs"] += 1
        e["seeds"].append(res.get("seed"))
        if sec is None:
            e["untimed"] += 1
        else:
            e["seconds"] += sec
    shares = {}
    for name, b in (budgets or {}).items():
        members = [str(x) for x in b.get("experiments", [])]
        shares[str(name)] = {"minutes": sum(exps[m]["seconds"] for m in members if m in exps) / 60.0,
                             "budget_minutes": b.get("minutes"), "experiments": members,
                             "runs": sum(exps[m]["runs"] for m in members if m in exps)}
    return {"experiments": exps, "shares": shares}


def render_compute_md(comp: Mapping) -> str:
    lines = ["## Compute: recorded wall time of each run, without the upstream stages it trained first",
             "", "| experiment | runs | seeds | minutes | per run |", "|---|---|---|---|---|"]
    for exp, e in comp["experiments"].items():
        per = e["seconds"] / 60.0 / max(1, e["runs"] - e["untimed"])
        note = f" ({e['untimed']} untimed)" if e["untimed"] else ""
        lines.append(f"| {exp} | {e['runs']}{note} | {' '.join(str(s) for s in e['seeds'])} | "
                     f"{e['seconds'] / 60.0:.1f} | {per:.1f} |")
    if comp.get("shares"):
        lines += ["", "| share | experiments | runs | minutes | budget |", "|---|---|---|---|---|"]
        for name, sh in comp["shares"].items():
            budget = "" if sh["budget_minutes"] is None else f"{sh['budget_minutes']:g}"
            lines.append(f"| {name} | {', '.join(sh['experiments'])} | {sh['runs']} | {sh['minutes']:.1f} | "
                         f"{budget} |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------- cells
def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _mean(v: Sequence[float]) -> float | None:
    return sum(v) / len(v) if v else None


def _sample_std(v: Sequence[float]) -> float | None:
    if len(v) < 2:
        return None
    m = sum(v) / len(v)
    return math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1))


def metric_cell(metrics: Sequence[Mapping | None], seeds_asked: int, paper: float | None) -> dict:
    """One Tables I–III cell from each run's ``{"mean", "std"}`` of a metric: ``{"mean" (over runs), "std_seeds"
    (sample std of the runs' means; None under 2 runs), "std_clips" (the mean of the runs' std over test clips),
    "seeds", "seeds_asked", "paper", "status"}``; status "not yet" without runs, "n/a" when no run has a number."""
    means = [m["mean"] for m in metrics if m and _finite(m.get("mean"))]
    stds = [m["std"] for m in metrics if m and _finite(m.get("mean")) and _finite(m.get("std"))]
    status = "not yet" if not metrics else ("n/a" if not means else "ok")
    return {"mean": _mean(means), "std_seeds": _sample_std(means), "std_clips": _mean(stds), "seeds": len(means),
            "seeds_asked": seeds_asked, "paper": paper, "status": status}


def wilson(successes: int, n: int, z: float = WILSON_Z) -> tuple[float, float] | None:
    """The Wilson score interval of a binomial proportion (95 % for the default z); None for n = 0."""
    if n <= 0:
        return None
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def build_tables(runs: Mapping[str, Sequence[Mapping]], seeds_asked: int,
                 table4_runs: Sequence[Mapping] = (), table4_seeds: int = 1) -> dict:
    """Tables I–III (``"rows"``: row label -> {"experiment", "seeds", "cells": metric -> :func:`metric_cell`}; the
    paper's rows, then a row per other experiment of ``runs`` (its name; no paper number), then the no-motion
    reference), Table IV (``"table4"``), the gains over no motion, the K runs paired by seed and on shared frames."""
    rows: dict[str, dict] = {}
    paper_exps = {exp for _, exp, _ in PAPER_ROWS}
    extra = [(exp, exp, (None,) * len(KEYS)) for exp in runs if exp not in paper_exps]
    for label, exp, paper in (*PAPER_ROWS, *extra):
        rs = list(runs.get(exp, []))
        rows[label] = {"experiment": exp, "seeds": sorted(r.get("seed") for r in rs),
                       "runs": [r["_path"] for r in rs],
                       "cells": {k: metric_cell([r["metrics"].get(k) for r in rs], seeds_asked, p)
                                 for k, p in zip(KEYS, paper)}}
    refs = [r for _, exp, _ in (*PAPER_ROWS, *extra) for r in runs.get(exp, []) if _sel(r, "references", "no_motion")]
    by_seed: dict[str, list[dict]] = defaultdict(list)
    for r in refs:
        by_seed[str(r.get("seed"))].append(r)

    def seed_reference(rs: list[dict], k: str) -> dict | None:
        """A seed's no-motion metric: the mean over its runs (the same hand network's boxes of t, each at its run's
        validation-chosen threshold), so the row's ± is over seeds as every other row's."""
        ms = [m for r in rs if (m := _sel(r, "references", "no_motion", "metrics", k)) and _finite(m.get("mean"))]
        if not ms:
            return None
        return {"mean": _mean([m["mean"] for m in ms]),
                "std": _mean([m["std"] for m in ms if _finite(m.get("std"))]) if any(
                    _finite(m.get("std")) for m in ms) else None}

    rows[NO_MOTION] = {"experiment": None, "seeds": sorted({r.get("seed") for r in refs}, key=str),
                       "runs": [r["_path"] for r in refs],
                       "cells": {k: metric_cell([seed_reference(rs, k) for rs in by_seed.values()],
                                                seeds_asked if by_seed else 1, None) for k in KEYS}}
    by_exp = {exp: list(runs.get(exp, [])) for _, exp, _ in (*PAPER_ROWS, *extra)}
    gains = {label: _gains([r for r in by_exp[exp] if _sel(r, "references", "no_motion")])
             for label, exp, _ in (*PAPER_ROWS, *extra)}
    paired = {f"{a} vs {b}": p for a, b in PAIRED if (p := _paired(by_exp.get(a, []), by_exp.get(b, [])))}
    frames = {f"{a} vs {b}": p for a, b in PAIRED if (p := _paired_frames(by_exp.get(a, []), by_exp.get(b, [])))}
    return {"rows": rows, "table4": build_table4(table4_runs, table4_seeds), "gain_over_no_motion": gains,
            "paired_by_seed": paired, "paired_frames": frames, "seeds_asked": seeds_asked}


def _episode_counts(combo: Mapping, task: str) -> tuple[int, int] | None:
    eps = [e for e in combo.get("episodes") or [] if e.get("task") == task and "success" in e]
    if eps:
        return sum(bool(e["success"]) for e in eps), len(eps)
    m = _sel(combo, "metrics", f"{task}/success_rate")
    if m and _finite(m.get("mean")) and m.get("n"):
        return round(m["mean"] * m["n"]), int(m["n"])
    return None


def _combinations(res: Mapping) -> dict[str, dict]:
    """A table4 run's combinations: key -> {"name", "metrics", "episodes"} or {"name", "status"}; from the sim
    rollout record, else from the ``sim/<c>/<task>/<measure>`` metrics."""
    combos = _sel(res, "extra", "sim_rollout", "combinations")
    if isinstance(combos, Mapping) and combos:
        return {k: dict(v) for k, v in combos.items()}
    out: dict[str, dict] = {}
    for k, v in (res.get("metrics") or {}).items():
        parts = str(k).split("/")
        if len(parts) == 4 and parts[0] == "sim":
            out.setdefault(parts[1], {"name": parts[1], "metrics": {}})["metrics"][f"{parts[2]}/{parts[3]}"] = v
    return out


def build_table4(runs: Sequence[Mapping], seeds_asked: int = 1) -> dict:
    """Table IV: ``{"tasks", "rows": name -> {"paper", "reference", "status", "seeds", "seeds_asked", "tasks": task
    -> {"successes", "episodes", "rate", "rate_std_seeds", "wilson": [lo, hi]}}}``, the paper's four rows first."""
    from ego_lightning.classes import TASKS

    tasks: list[str] = []
    for r in runs:
        for t in _sel(r, "extra", "sim_rollout", "tasks") or []:
            if t not in tasks:
                tasks.append(t)
    per: dict[str, list[dict]] = defaultdict(list)
    order: list[str] = list(TABLE4_PAPER)
    for r in runs:
        for combo in _combinations(r).values():
            name = str(combo.get("name"))
            per[name].append(combo)
            if name not in order:
                order.append(name)
            for key in combo.get("metrics") or {}:
                t = key.split("/")[0]
                if key.endswith("/success_rate") and t not in tasks:
                    tasks.append(t)
    tasks = tasks or list(TASKS)
    rows: dict[str, dict] = {}
    for name in order:
        combos = [c for c in per.get(name, []) if "metrics" in c]
        row = {"paper": TABLE4_PAPER.get(name), "reference": name not in TABLE4_PAPER, "seeds": len(combos),
               "seeds_asked": seeds_asked, "tasks": {},
               "status": "ok" if combos else next((c.get("status") for c in per.get(name, []) if c.get("status")),
                                                  "not yet")}
        for t in tasks:
            counts = [c for c in (_episode_counts(x, t) for x in combos) if c]
            if not counts:
                row["tasks"][t] = None
                continue
            s, n = sum(c[0] for c in counts), sum(c[1] for c in counts)
            rates = [c[0] / c[1] for c in counts]
            row["tasks"][t] = {"successes": s, "episodes": n, "rate": s / n, "rate_std_seeds": _sample_std(rates),
                               "wilson": list(wilson(s, n) or (None, None))}
        rows[name] = row
    return {"tasks": tasks, "rows": rows, "runs": [r["_path"] for r in runs]}


# ----------------------------------------------------------------------------------------------- analyses
def _paired(runs_a: list[dict], runs_b: list[dict]) -> dict | None:
    """Per metric of :data:`GAIN_KEYS`, over the seeds both experiments ran: the signed difference a − b (positive:
    a is better) per seed, its mean and standard deviation over seeds, and in how many seeds a is better."""
    b_of = {r.get("seed"): r for r in runs_b}
    pairs = sorted(((r.get("seed"), r, b_of[r.get("seed")]) for r in runs_a if r.get("seed") in b_of),
                   key=lambda p: str(p[0]))
    if not pairs:
        return None
    out = {}
    for key, sign in GAIN_KEYS.items():
        d = {seed: sign * (ra["metrics"][key]["mean"] - rb["metrics"][key]["mean"]) for seed, ra, rb in pairs
             if _finite(ra["metrics"][key].get("mean")) and _finite(rb["metrics"][key].get("mean"))}
        if not d:
            continue
        v = list(d.values())
        out[key] = {"per_seed": d, "mean": sum(v) / len(v), "std": _sample_std(v), "wins": sum(x > 0 for x in v),
                    "seeds": len(v)}
    return out or None


def _ground_truth(res: dict):
    """A ``(clip_id, frame) -> boxes`` reader of the clips a regressor run was tested on (its feature cache names
    them), or None when they are not on this machine."""
    from ego_lightning.data.features import FeatureCache
    from ego_lightning.data.formats import videos as vd

    features = ((res.get("config") or {}).get("data") or {}).get("features_dir")
    try:
        boxes_dir = Path(FeatureCache(features).meta["data_root"]) / "boxes"
    except (TypeError, FileNotFoundError, KeyError):
        return None
    if not boxes_dir.is_dir():
        return None
    cache: dict[str, dict] = {}

    def gt(clip_id: str, frame: int) -> list:
        if clip_id not in cache:
            cache[clip_id] = vd.read_boxes(boxes_dir / f"{clip_id}.csv")
        return cache[clip_id].get(frame, [])

    return gt


def _paired_frames(runs_a: list[dict], runs_b: list[dict]) -> dict | None:
    """Per seed both experiments ran (with predictions and clips on this machine): both runs' distances on the
    (frame, class) pairs that both predict (:func:`ego_lightning.evaluation.metrics.paired_distances`), for
    ``dist_all`` and ``dist_right``: ``{seed: {key: {"a", "b", "n"}}}``. The first run's frames must be among the
    second's (K=10's windows start at frame 9, K=1's at 0)."""
    from ego_lightning.evaluation.metrics import paired_distances
    from ego_lightning.evaluation.predictions import read_predictions, records_from_lines

    b_of = {r.get("seed"): r for r in runs_b}
    out = {}
    for ra in sorted(runs_a, key=lambda r: str(r.get("seed"))):
        rb = b_of.get(ra.get("seed"))
        paths = [Path(((r or {}).get("extra") or {}).get("predictions") or "") for r in (ra, rb)]
        gt = _ground_truth(ra) if rb is not None else None
        if gt is None or not all(p.is_file() for p in paths):
            continue
        recs = [records_from_lines(read_predictions(p), gt) for p in paths]
        try:
            d = paired_distances(recs[0], recs[1], ("a", "b"))
        except KeyError as e:  # e.g. runs tested on other frames (limit_test_batches): no pairing, no crash
            log.warning("tables: paired frames of seed %s skipped: %s", ra.get("seed"), e)
            continue
        out[ra.get("seed")] = {k: {"a": v["a"]["mean"], "b": v["b"]["mean"], "n": v["a"]["n"]} for k, v in d.items()}
    return out or None


def _gains(runs: list[dict]) -> dict | None:
    """Per metric of :data:`GAIN_KEYS`: the mean over runs of (method − that run's own no-motion reference), signed
    so that positive is better, and in how many runs it is positive. Each run's reference is judged on the run's
    own test frames (a K-window starts at frame K−1), so this compares methods fairly across K."""
    out = {}
    for key, sign in GAIN_KEYS.items():
        g = [sign * (r["metrics"][key]["mean"] - r["references"]["no_motion"]["metrics"][key]["mean"]) for r in runs
             if _finite(r["metrics"][key].get("mean"))
             and _finite(_sel(r, "references", "no_motion", "metrics", key, "mean"))]
        if g:
            out[key] = {"mean": sum(g) / len(g), "min": min(g), "wins": sum(v > 0 for v in g), "runs": len(g)}
    return out or None


# ----------------------------------------------------------------------------------------------- formatting
def cell_text(c: Mapping, tex: bool = False) -> str:
    """``ours ± std over seeds (± std over clips) [n/N seeds] / paper N`` (Tables I–III; ``tex``: without the
    word "paper", the column head says it)."""
    pm = "±"
    paper = "—" if c.get("paper") is None else f"{c['paper']:.2f}"
    paper = f"paper {paper}" if not tex else paper
    if c["status"] != "ok":
        return f"{c['status']} / {paper}" if c.get("paper") is not None else c["status"]
    s = f"{c['mean']:.2f}"
    if c.get("std_seeds") is not None:
        s += f" {pm} {c['std_seeds']:.2f}"
    if c.get("std_clips") is not None:
        s += f" ({pm} {c['std_clips']:.2f})"
    if c["seeds"] < c["seeds_asked"]:
        s += f" [{c['seeds']}/{c['seeds_asked']} seeds]"
    return f"{s} / {paper}" if c.get("paper") is not None else s


def table4_cell(t: Mapping | None, seeds_asked: int = 1, seeds: int = 1) -> str:
    if not t:
        return "not yet"
    lo, hi = t["wilson"]
    s = f"{t['rate']:.2f} ({t['successes']}/{t['episodes']}; 95% CI {lo:.2f}–{hi:.2f})"
    if seeds < seeds_asked:
        s += f" [{seeds}/{seeds_asked} seeds]"
    return s


def _legend(built: Mapping, spec: Mapping) -> str:
    return (f"Ours (synthetic world, scale {spec.get('scale')}, data seed {spec.get('data_seed')}, seeds "
            f"{list(spec.get('seeds') or [])}): mean over seeds of each run's mean over test clips ± std over seeds "
            "(± mean over runs of the std over test clips, the paper's ±) [seeds when fewer than asked] / the "
            "paper's number (Lee & Ryoo, ICRA 2017). \"not yet\": no run.")


def table_rows(built: Mapping, metrics: Sequence[str]) -> list[tuple[str, list[dict]]]:
    return [(label, [row["cells"][k] for k in metrics]) for label, row in built["rows"].items()]


def render_md(built: Mapping, stem: str, spec: Mapping) -> str:
    title, metrics = TABLES[stem]
    lines = [f"## {title}", "", _legend(built, spec), "",
             "| Method | " + " | ".join(COLUMN[k] for k in metrics) + " |",
             "|---|" + "---|" * len(metrics)]
    for label, cells in table_rows(built, metrics):
        lines.append(f"| {label} | " + " | ".join(cell_text(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def render_csv(built: Mapping, stem: str) -> str:
    _, metrics = TABLES[stem]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["method", "experiment", "status", "seeds_asked"]
               + [f"{k}_{f}" for k in metrics for f in ("mean", "std_over_seeds", "mean_std_over_clips", "seeds",
                                                        "paper")])
    for label, row in built["rows"].items():
        cells = [row["cells"][k] for k in metrics]
        status = "ok" if any(c["status"] == "ok" for c in cells) else cells[0]["status"]
        out = [label, row["experiment"] or "", status, cells[0]["seeds_asked"]]
        for c in cells:
            out += [_num(c["mean"]), _num(c["std_seeds"]), _num(c["std_clips"]), c["seeds"], _num(c["paper"])]
        w.writerow(out)
    return buf.getvalue()


def _num(v: float | None) -> str:
    return "" if v is None else f"{v:.4f}"


def _tex_escape(s: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("±", r"$\pm$"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#"),
                 ("¹", r"$^{1}$"), ("²", r"$^{2}$"), ("—", "--"), ("–", "--")):
        s = s.replace(a, b)
    return s


def render_tex(built: Mapping, stem: str, spec: Mapping) -> str:
    title, metrics = TABLES[stem]
    lines = [r"\begin{table}[t]", r"\centering", r"\begin{tabular}{l" + "c" * len(metrics) + "}", r"\hline",
             "Method & " + " & ".join(_tex_escape(COLUMN[k]) + " (ours / paper)" for k in metrics) + r" \\",
             r"\hline"]
    for label, cells in table_rows(built, metrics):
        lines.append(" & ".join(_tex_escape(x) for x in [label, *(cell_text(c, tex=True) for c in cells)]) + r" \\")
    lines += [r"\hline", r"\end{tabular}", r"\caption{" + _tex_escape(f"{title}. {_legend(built, spec)}") + "}",
              r"\end{table}"]
    return "\n".join(lines) + "\n"


def _table4_lines(t4: Mapping) -> tuple[list[str], list[tuple[str, Mapping]]]:
    header = ["Combination", *(f"{t} success (ours)" for t in t4["tasks"]), "User study 1-5 (paper)"]
    rows = sorted(t4["rows"].items(), key=lambda kv: kv[1]["reference"])
    return header, rows


def render_table4_md(t4: Mapping, spec: Mapping) -> str:
    header, rows = _table4_lines(t4)
    lines = ["## Table IV: the closed loop (ours: simulated task success; the paper: a user study)", "",
             f"Ours: success rate over seeded episodes (successes/episodes pooled over the table4 runs, seeds "
             f"{list(spec.get('table4_seeds') or [])}, scale {spec.get('scale')}) with its 95% Wilson interval. "
             "The paper's column is its user-study score (1-5); the rows under the line are references the paper "
             "does not have.", "", "| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    refs_started = False
    for name, row in rows:
        if row["reference"] and not refs_started:
            refs_started = True
            lines.append("| *references* |" + " |" * (len(header) - 1))
        cells = ([table4_cell(row["tasks"].get(t), row["seeds_asked"], row["seeds"]) for t in t4["tasks"]]
                 if row["status"] == "ok" else [row["status"]] * max(1, len(t4["tasks"])))
        paper = "" if row["paper"] is None else f"{row['paper']:.2f}"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {paper} |")
    return "\n".join(lines) + "\n"


def render_table4_csv(t4: Mapping) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["combination", "reference", "status", "seeds", "seeds_asked", "paper_user_study"]
               + [f"{t}_{f}" for t in t4["tasks"] for f in ("success_rate", "successes", "episodes", "wilson_lo",
                                                           "wilson_hi", "rate_std_over_seeds")])
    for name, row in _table4_lines(t4)[1]:
        out = [name, int(row["reference"]), row["status"], row["seeds"], row["seeds_asked"], _num(row["paper"])]
        for t in t4["tasks"]:
            c = row["tasks"].get(t)
            out += (["", "", "", "", "", ""] if not c else
                    [_num(c["rate"]), c["successes"], c["episodes"], _num(c["wilson"][0]), _num(c["wilson"][1]),
                     _num(c["rate_std_seeds"])])
        w.writerow(out)
    return buf.getvalue()


def render_table4_tex(t4: Mapping) -> str:
    header, rows = _table4_lines(t4)
    lines = [r"\begin{table}[t]", r"\centering", r"\begin{tabular}{l" + "c" * (len(header) - 1) + "}", r"\hline",
             " & ".join(_tex_escape(h) for h in header) + r" \\", r"\hline"]
    refs_started = False
    for name, row in rows:
        if row["reference"] and not refs_started:
            refs_started = True
            lines.append(r"\hline")
        cells = ([table4_cell(row["tasks"].get(t), row["seeds_asked"], row["seeds"]) for t in t4["tasks"]]
                 if row["status"] == "ok" else [row["status"]] * max(1, len(t4["tasks"])))
        paper = "" if row["paper"] is None else f"{row['paper']:.2f}"
        lines.append(" & ".join(_tex_escape(x) for x in [name, *cells, paper]) + r" \\")
    lines += [r"\hline", r"\end{tabular}", r"\caption{Table IV: simulated task success (ours, 95\% Wilson "
              r"intervals) beside the paper's user-study scores (1--5).}", r"\end{table}"]
    return "\n".join(lines) + "\n"


SERIES_COLOURS = {"ours": (31, 119, 180), "paper": (150, 150, 150)}
TASK_COLOURS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40))


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: one bitmap size
        return ImageFont.load_default()


def _vertical_text(img, xy: tuple[int, int], text: str, font, fill=(0, 0, 0)) -> None:
    """``text`` rotated 90° with its end at ``xy`` (top centre of the label), reading upwards."""
    from PIL import Image, ImageDraw

    w, h = ImageDraw.Draw(img).textbbox((0, 0), text, font=font)[2:]
    tile = Image.new("RGBA", (w + 2, h + 2), (255, 255, 255, 0))
    ImageDraw.Draw(tile).text((1, 1), text, font=font, fill=fill)
    tile = tile.rotate(90, expand=True)
    img.paste(tile, (xy[0] - tile.width // 2, xy[1]), tile)


def bar_panels(path: Path, title: str, panels: Sequence[Mapping]) -> None:
    """A PNG of bar-chart panels side by side (Pillow only). Each panel: ``{"title", "groups": [label],
    "series": [{"name", "colour", "values": [float | None], "lo": [float | None], "hi": [float | None],
    "hatch": bool}], "ymax" (optional), "notes": {group index: text}}``; ``lo``/``hi``: error bar ends."""
    from PIL import Image, ImageDraw

    from ego_lightning.utils.io import atomic_path

    small, mid = _font(11), _font(13)

    def group_label(label: Any) -> str:
        return str(label).replace("¹", " (1)").replace("²", " (2)")[:40]  # the default font has no superscripts

    measure = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    longest = max([measure.textlength(group_label(g), font=small) for p in panels for g in p["groups"]] or [0])
    pw, top, left = 430, 70, 55
    bottom = max(120, int(longest) + 12)  # room for the longest group label, written upwards under the axis
    ph = top + 200 + bottom
    img = Image.new("RGB", (max(640, len(panels) * pw), ph), "white")
    draw = ImageDraw.Draw(img)
    draw.text((8, 6), title, font=mid, fill=(0, 0, 0))
    for p_i, panel in enumerate(panels):
        x0, plot_w, plot_h = p_i * pw + left, pw - left - 15, ph - top - bottom
        vals = [v for s in panel["series"] for key in ("values", "hi") for v in s.get(key) or [] if v is not None]
        ymax = float(panel.get("ymax") or (max(vals) * 1.1 if vals and max(vals) > 0 else 1.0))

        def y_of(v: float, plot_h: int = plot_h, ymax: float = ymax) -> float:
            return top + plot_h - plot_h * max(0.0, min(float(v), ymax)) / ymax

        draw.text((x0, top - 44), str(panel.get("title", "")), font=mid, fill=(0, 0, 0))
        draw.line([(x0, top), (x0, top + plot_h), (x0 + plot_w, top + plot_h)], fill=(0, 0, 0))
        for t in range(5):
            v = ymax * t / 4
            draw.line([(x0 - 4, y_of(v)), (x0, y_of(v))], fill=(0, 0, 0))
            draw.text((x0 - left + 2, y_of(v) - 6), f"{v:.3g}", font=small, fill=(0, 0, 0))
        groups, series = panel["groups"], panel["series"]
        gw = plot_w / max(1, len(groups))
        bw = gw * 0.8 / max(1, len(series))
        for g_i, label in enumerate(groups):
            gx = x0 + g_i * gw + gw * 0.1
            for s_i, s in enumerate(series):
                v = s["values"][g_i]
                if v is None:
                    continue
                bx = gx + s_i * bw
                draw.rectangle([bx, y_of(v), bx + bw - 2, top + plot_h], fill=s["colour"], outline=(0, 0, 0))
                if s.get("hatch"):
                    for hy in range(int(y_of(v)) + 4, top + plot_h, 6):
                        draw.line([(bx, hy), (bx + bw - 2, hy - 4)], fill=(255, 255, 255))
                lo, hi = (s.get("lo") or [None] * len(groups))[g_i], (s.get("hi") or [None] * len(groups))[g_i]
                if lo is not None and hi is not None:
                    cx = bx + (bw - 2) / 2
                    draw.line([(cx, y_of(lo)), (cx, y_of(hi))], fill=(0, 0, 0), width=2)
                    for yy in (y_of(lo), y_of(hi)):
                        draw.line([(cx - 3, yy), (cx + 3, yy)], fill=(0, 0, 0), width=2)
            note = (panel.get("notes") or {}).get(g_i)
            if note:
                _vertical_text(img, (int(gx + bw / 2), top + plot_h - 80), note, small, fill=(120, 0, 0))
            _vertical_text(img, (int(x0 + g_i * gw + gw / 2), top + plot_h + 4), group_label(label), small)
        lx = x0 + plot_w - 110
        for s_i, s in enumerate(series):  # the legend, above the plot
            ly = top - 44 + 14 * (s_i % 3)
            lxx = lx - 110 * (s_i // 3)
            draw.rectangle([lxx, ly + 2, lxx + 10, ly + 12], fill=s["colour"])
            draw.text((lxx + 14, ly), str(s["name"]), font=small, fill=(0, 0, 0))
    with atomic_path(path) as tmp:
        img.save(tmp, format="PNG")


def chart(built: Mapping, stem: str, path: Path) -> None:
    """Bars per method: ours (error bars: ± std over seeds) beside the paper's number, one panel per metric."""
    title, metrics = TABLES[stem]
    labels = list(built["rows"])
    panels = []
    for k in metrics:
        cells = [built["rows"][lb]["cells"][k] for lb in labels]
        ours = [c["mean"] if c["status"] == "ok" else None for c in cells]
        sd = [c["std_seeds"] or 0.0 for c in cells]
        panels.append({"title": COLUMN[k], "groups": labels, "notes": {i: c["status"] for i, c in enumerate(cells)
                                                                        if c["status"] != "ok"},
                       "series": [{"name": "ours", "colour": SERIES_COLOURS["ours"], "values": ours,
                                   "lo": [None if v is None else v - s for v, s in zip(ours, sd)],
                                   "hi": [None if v is None else v + s for v, s in zip(ours, sd)]},
                                  {"name": "paper", "colour": SERIES_COLOURS["paper"], "hatch": True,
                                   "values": [c["paper"] for c in cells]}]})
    bar_panels(path, title, panels)


def chart_table4(t4: Mapping, path: Path) -> None:
    """Success rate per combination and task (error bars: the 95 % Wilson interval), and the paper's user study."""
    rows = _table4_lines(t4)[1]
    names = [n for n, _ in rows]
    series = []
    for j, t in enumerate(t4["tasks"]):
        cs = [row["tasks"].get(t) if row["status"] == "ok" else None for _, row in rows]
        series.append({"name": t, "colour": TASK_COLOURS[j % len(TASK_COLOURS)],
                       "values": [c["rate"] if c else None for c in cs],
                       "lo": [c["wilson"][0] if c else None for c in cs],
                       "hi": [c["wilson"][1] if c else None for c in cs]})
    notes = {i: row["status"][:30] for i, (_, row) in enumerate(rows) if row["status"] != "ok"}
    bar_panels(path, "Table IV: simulated success rate (ours, 95% Wilson) and the paper's user study (1-5)", [
        {"title": "success rate (ours)", "groups": names, "series": series, "ymax": 1.0, "notes": notes},
        {"title": "user study (paper, 1-5)", "groups": list(TABLE4_PAPER), "ymax": 5.0,
         "series": [{"name": "paper", "colour": SERIES_COLOURS["paper"], "hatch": True,
                     "values": list(TABLE4_PAPER.values())}]}])


def write_tables(built: Mapping, folder: str | Path, spec: Mapping) -> list[Path]:
    """``table{1,2,3,4}.{md,csv,tex,png}`` and ``tables.json`` under ``folder``, each written atomically."""
    from ego_lightning.utils.io import atomic_write_json, atomic_write_text

    folder = Path(folder)
    written = []
    for stem in TABLES:
        for ext, text in (("md", render_md(built, stem, spec)), ("csv", render_csv(built, stem)),
                          ("tex", render_tex(built, stem, spec))):
            atomic_write_text(folder / f"{stem}.{ext}", text)
            written.append(folder / f"{stem}.{ext}")
        chart(built, stem, folder / f"{stem}.png")
        written.append(folder / f"{stem}.png")
    t4 = built["table4"]
    for ext, text in (("md", render_table4_md(t4, spec)), ("csv", render_table4_csv(t4)),
                      ("tex", render_table4_tex(t4))):
        atomic_write_text(folder / f"table4.{ext}", text)
        written.append(folder / f"table4.{ext}")
    chart_table4(t4, folder / "table4.png")
    written.append(folder / "table4.png")
    if built.get("compute"):
        atomic_write_text(folder / "compute.md", render_compute_md(built["compute"]))
        written.append(folder / "compute.md")
    atomic_write_json(folder / "tables.json", {"spec": dict(spec), **built})
    written.append(folder / "tables.json")
    return written


def format_tables(built: Mapping, spec: Mapping | None = None) -> str:
    """The printed report: Tables I–IV as markdown, then the gains and the paired-by-seed analyses."""
    spec = spec or {}
    parts = [render_md(built, stem, spec) for stem in TABLES]
    if built.get("table4", {}).get("rows"):
        parts.append(render_table4_md(built["table4"], spec))
    lines = ["\n".join(parts)]
    gains = {label: g for label, g in (built.get("gain_over_no_motion") or {}).items() if g}
    if gains:
        lines += ["", "Gain over the no-motion reference on each run's own test frames (F: method − no motion; "
                  "distances: no motion − method; positive is better): mean over runs "
                  "[worst run; runs that gain / runs]",
                  f"{'method':32s} | " + " | ".join(f"{k:>28s}" for k in GAIN_KEYS)]
        for label, g in gains.items():
            cells = [f"{g[k]['mean']:+.2f} [{g[k]['min']:+.2f}; {g[k]['wins']}/{g[k]['runs']}]" if k in g else "n/a"
                     for k in GAIN_KEYS]
            lines.append(f"{label:32s} | " + " | ".join(f"{c:>28s}" for c in cells))
    paired = built.get("paired_by_seed") or {}
    if paired:
        lines += ["", "Paired by seed (the same hand network, data and test clips; positive: the first is better): "
                  "mean ± std over seeds [seeds where the first is better / seeds]; per seed",
                  f"{'experiments':32s} | " + " | ".join(f"{k:>40s}" for k in GAIN_KEYS)]
        for label, pr in paired.items():
            cells = []
            for k in GAIN_KEYS:
                c = pr.get(k)
                if not c:
                    cells.append("n/a")
                    continue
                spread = f" ± {c['std']:.2f}" if c["std"] is not None else ""
                seeds = " ".join(f"{v:+.2f}" for v in c["per_seed"].values())
                cells.append(f"{c['mean']:+.2f}{spread} [{c['wins']}/{c['seeds']}] ({seeds})")
            lines.append(f"{label:32s} | " + " | ".join(f"{c:>40s}" for c in cells))
    if (built.get("compute") or {}).get("experiments"):
        lines += ["", render_compute_md(built["compute"])]
    frames = built.get("paired_frames") or {}
    if frames:
        lines += ["", "Paired frames (each seed's two runs on the (frame, class) pairs both predict): first / second "
                  "(pairs)",
                  f"{'experiments':32s} | {'seed':>4s} | {'dist all':>24s} | {'dist right':>24s}"]
        for label, per_seed in frames.items():
            for seed, d in per_seed.items():
                cells = [f"{d[k]['a']:.2f} / {d[k]['b']:.2f} ({d[k]['n']})" if d[k]["n"] else "n/a"
                         for k in ("dist_all", "dist_right")]
                lines.append(f"{label:32s} | {seed!s:>4s} | " + " | ".join(f"{c:>24s}" for c in cells))
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------- running
def known_experiments() -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml"))


@contextmanager
def hydra_context() -> Iterator[None]:
    """A Hydra context for the compose API: the running app's (``@hydra.main``), else ``conf/``."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        yield
        return
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        yield


def compose_tables(overrides: Sequence[str] = ()) -> DictConfig:
    """``conf/tables.yaml`` with command-line style overrides (as ``python -m ego_lightning.tables`` gets it)."""
    from hydra import compose

    with hydra_context():
        return compose(config_name="tables", overrides=list(overrides))


def compose_run(cfg: DictConfig, experiment: str, seed: int) -> DictConfig:
    """The config ``python -m ego_lightning.train +experiment=<experiment> seed=<seed> scale=<cfg.scale>
    data_seed=<cfg.data_seed> <cfg.overrides>`` runs with, its paths those of ``cfg`` (output dir: the
    deterministic ``<tables_dir>/runs/<scale>/<experiment>/seed<seed>``; a run the store holds is trained there
    instead, by :func:`ego_lightning.pipeline.ensure_stage`)."""
    from ego_lightning.pipeline import CHOICE_GROUPS

    ovr = (f"+experiment={experiment}", f"scale={_scale(cfg)}", f"data_seed={cfg.data_seed}",
           *[str(o) for o in cfg.overrides or []])
    run, choices = _compose_train(ovr)
    run = copy.deepcopy(run)
    out = Path(str(cfg.tables_dir)) / "runs" / _scale(cfg) / experiment / f"seed{seed}"
    with open_dict(run):
        run.seed = int(seed)  # a plain value: the same config as composing with `seed=<seed>` (the last override)
        run.pipeline.choices = {g: choices[g] for g in CHOICE_GROUPS if choices.get(g)}  # as the CLI's HydraConfig
        for key in ("root_dir", "data_dir", "outputs_dir", "stage_store"):
            run.paths[key] = str(OmegaConf.select(cfg, f"paths.{key}"))
        run.paths.output_dir = run.paths.log_dir = str(out)
    return run


@functools.lru_cache(maxsize=64)
def _compose_train(overrides: tuple[str, ...]) -> tuple[DictConfig, dict]:
    """``conf/train.yaml`` composed with ``overrides`` (without Hydra's node) and its group choices; one compose
    per experiment serves all its seeds (callers copy it)."""
    from hydra import compose

    try:
        with hydra_context():
            run = compose(config_name="train", overrides=list(overrides), return_hydra_config=True)
    except Exception as e:  # noqa: BLE001 - a bad override is the user's to fix
        raise UserError(f"cannot compose a run with overrides {list(overrides)}: {e}") from None
    choices = dict(run.hydra.runtime.choices)
    with open_dict(run):
        del run["hydra"]
    return run, choices


def _scale(cfg: DictConfig) -> str:
    """The scale preset's name (``scale=<name>``; the tables config holds the preset as its ``scale`` node)."""
    return str(OmegaConf.select(cfg, "scale.name") if isinstance(cfg.scale, DictConfig) else cfg.scale)


def expected_key(run: DictConfig) -> dict:
    from ego_lightning.pipeline import store_key, upstream_keys

    return store_key(run, upstream_keys(run))


GIVEN_CKPT = {"regressor": "callbacks.sim_rollout.perception_ckpt"}
"""Where a run names the given checkpoint of an upstream stage (default ``<name>_ckpt``: ``hand_net_ckpt``, ...)."""


def _upstream_given(run: DictConfig, name: str) -> bool:
    """Whether ``run`` gives the checkpoint of its upstream ``name`` (then the pipeline uses it, nothing to ensure)."""
    return bool(OmegaConf.select(run, GIVEN_CKPT.get(name, f"{name}_ckpt")))


class NotStored(Exception):
    """A run that :meth:`Runner.ensure` would have to train (``reuse_only=True``)."""


class Runner:
    """Reuses or trains runs and their upstream stages, printing one line per stage (``say``), each stage once."""

    def __init__(self, say: Callable[[str], None] = print):
        self.say = say
        self.done: dict[str, dict] = {}
        self.trained: list[str] = []

    def ensure(self, run: DictConfig, label: str, reuse_only: bool = False) -> dict:
        """The finished run of ``run``: ``{"results" (path), "run_dir", "key", "reused", "seconds"}``. Its upstream
        stages first (each composed as the pipeline composes it); its store key is the one
        :func:`ego_lightning.pipeline.ensure_stage` computes (:func:`~ego_lightning.pipeline.upstream_keys`), from
        the upstream keys found here. ``reuse_only``: raise :class:`NotStored` instead of training."""
        from ego_lightning.pipeline import compose_upstream, store_key, upstream_keys
        from ego_lightning.utils import stages as store

        upstream = OmegaConf.select(run, "pipeline.upstream")
        upstream = OmegaConf.to_container(upstream, resolve=True) if isinstance(upstream, DictConfig) else {}
        up_keys = {}
        for name, spec in upstream.items():
            spec = dict(spec or {})
            sub = compose_upstream(run, spec.get("experiment", name), list(spec.get("overrides") or []))
            if _upstream_given(run, name):  # the pipeline uses the given checkpoint: nothing to ensure
                up_keys[name] = store_key(sub, upstream_keys(sub))["key"]
            else:
                up_keys[name] = self.ensure(sub, f"{label} <- {name} ({spec.get('experiment', name)})",
                                            reuse_only)["key"]["key"]
        key = store_key(run, up_keys)
        ident = f"{key['stage']}:{key['key']}"
        if ident in self.done:
            return self.done[ident]
        t0 = time.perf_counter()
        if not run.get("train", True):
            got = self._ensure_untrained(run, key, reuse_only)
        elif (rec := store.lookup(run.paths.stage_store, key["stage"], key["key"])) is not None:
            got = {"results": rec.get("results") or str(Path(rec["run_dir"]) / "results.json"),
                   "run_dir": rec["run_dir"], "key": key, "reused": True}
        elif reuse_only:
            raise NotStored(label)
        else:
            from ego_lightning.pipeline import ensure_stage

            rec = ensure_stage(run)  # under the store's lock: trains it unless a parallel job just did
            got = {"results": rec.get("results") or str(Path(rec["run_dir"]) / "results.json"),
                   "run_dir": rec["run_dir"], "key": key, "reused": rec["reused"]}
        got["seconds"] = time.perf_counter() - t0
        if got["reused"]:
            self.say(f"{label}: reused {got['run_dir']} ({got['seconds']:.1f} s)")
        else:
            self.trained.append(ident)
            self.say(f"{label}: ran in {got['seconds']:.1f} s -> {got['run_dir']}")
        self.done[ident] = got
        return got

    def ensure_all(self, runs: Sequence[tuple[DictConfig, str]], jobs: int, log_dir: Path) -> list[dict]:
        """:meth:`ensure` of every ``(run, label)``, ``jobs`` of them at once, each in a spawned process with
        ``cpus // jobs`` torch threads and its output in ``log_dir/<label>.log`` (what is single-threaded in a run,
        KAZE, the simulator, data loading, then overlaps; ``benchmarks/bench_jobs.py``). Returns the runs' results
        in the given order. A stage that two runs need is trained by the first to take the stage store's lock; the
        other waits and reuses it. After a failed run the running ones finish, the waiting ones are dropped, and the
        first error is raised (a rerun resumes from the store)."""
        import multiprocessing
        import os
        from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait

        out: list[dict | None] = [None] * len(runs)
        todo = []
        for i, (run, label) in enumerate(runs):  # the finished ones here, in order (no process to start)
            said, say = [], self.say
            self.say = said.append
            try:
                out[i] = self.ensure(run, label, reuse_only=True)
            except NotStored:
                todo.append(i)
                continue
            finally:
                self.say = say
            for line in said:
                self.say(line)
        if not todo:
            return out  # type: ignore[return-value]
        threads = max(1, len(os.sched_getaffinity(0)) // jobs)
        log_dir.mkdir(parents=True, exist_ok=True)
        self.say(f"tables: {len(todo)} runs to train, {jobs} at a time, {threads} torch thread(s) each; logs in "
                 f"{log_dir}")
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=job_process_init, initargs=(threads,)) as pool:
            futures = {pool.submit(_ensure_job, *runs[i], str(log_dir / f"{runs[i][1].replace(' ', '_')}.log")): i
                       for i in todo}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_EXCEPTION)
                for f in finished:
                    if f.exception() is not None:
                        for p in pending:
                            p.cancel()
                        wait(pending)
                        raise f.exception()
                    got, lines, trained = f.result()
                    for line in lines:
                        self.say(line)
                    self.trained += [t for t in trained if t not in self.trained]
                    out[futures[f]] = got
        return out  # type: ignore[return-value]

    @staticmethod
    def _ensure_untrained(run: DictConfig, key: dict, reuse_only: bool = False) -> dict:
        """A run that trains nothing (``train=false``): finished when its deterministic dir's results.json holds
        its store key (results.json is written atomically, last)."""
        from ego_lightning.train import train

        run_dir = Path(str(run.paths.output_dir))
        res, _ = read_result(run_dir / "results.json")
        if res is not None and _sel(res, "config", "store", "key") == key["key"]:
            return {"results": res["_path"], "run_dir": str(run_dir), "key": key, "reused": True}
        if reuse_only:
            raise NotStored(str(run_dir))
        train(run)
        return {"results": str(run_dir / "results.json"), "run_dir": str(run_dir), "key": key, "reused": False}


def _ensure_job(run: DictConfig, label: str, log_path: str) -> tuple[dict, list[str], list[str]]:
    """One run of :meth:`Runner.ensure_all` in its job process: ``(its result, the lines said, what it trained)``;
    the process's logging and output go to ``log_path``."""
    import contextlib

    lines: list[str] = []
    with open(log_path, "a", buffering=1) as f, contextlib.redirect_stdout(f), contextlib.redirect_stderr(f):
        handler = logging.StreamHandler(f)
        handler.setFormatter(logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"))
        root = logging.getLogger()
        root.addHandler(handler)
        root.setLevel(logging.INFO)
        try:
            runner = Runner(lines.append)
            with hydra_context():
                got = runner.ensure(run, label)
        finally:
            root.removeHandler(handler)
    return got, lines, runner.trained


def _specs(cfg: DictConfig) -> tuple[list[str], list[int], list[int], dict[str, dict]]:
    methods = [str(m) for m in cfg.methods]
    seeds = list(dict.fromkeys(int(s) for s in cfg.seeds))
    t4_seeds = list(dict.fromkeys(int(s) for s in cfg.table4.seeds))
    specs = {m: {"scale": _scale(cfg), "data_seed": cfg.data_seed, "seeds": seeds} for m in methods}
    if cfg.table4.get("run", True):
        specs[str(cfg.table4.experiment)] = {"scale": _scale(cfg), "data_seed": cfg.data_seed, "seeds": t4_seeds}
    return methods, seeds, t4_seeds, specs


def check_names(cfg: DictConfig) -> None:
    """Unknown experiments or scale: a UserError naming them and the known ones (before anything runs)."""
    from ego_lightning.config import SCALES

    known = known_experiments()
    names = [str(m) for m in cfg.methods] + ([str(cfg.table4.experiment)] if cfg.table4.get("run", True) else [])
    bad = [m for m in dict.fromkeys(names) if m not in known]
    if bad:
        raise UserError(f"unknown experiment(s) {', '.join(bad)} in methods/table4.experiment (no "
                        f"conf/experiment/<name>.yaml); known: {', '.join(known)}")
    scales = sorted({*SCALES, *(p.stem for p in (CONF_DIR / "scale").glob("*.yaml"))})
    if _scale(cfg) not in scales:
        raise UserError(f"unknown scale {_scale(cfg)!r}; known: {', '.join(scales)}")


def make_tables(cfg: DictConfig, say: Callable[[str], None] = print) -> dict:
    """The whole command (see the module docstring); returns ``{"tables", "warnings", "files", "trained"}``."""
    methods, seeds, t4_seeds, specs = _specs(cfg)
    t4_exp = str(cfg.table4.experiment)
    runner = Runner(say)
    warnings: list[str] = []
    with hydra_context():
        check_names(cfg)  # before anything runs (run=false: a misspelt name would silently give "not yet")
        if cfg.run:
            asked = [(m, s) for m in methods for s in seeds]
            asked += [(t4_exp, s) for s in t4_seeds] if cfg.table4.get("run", True) else []
            results: list[dict] = []
            expected: dict = {}  # each result is the store's run of its key: no second key check (a given
            # upstream checkpoint makes the run's own recorded key a "weights:" one, see pipeline.prepare)
            runs_asked = [(compose_run(cfg, exp, seed), f"{exp} seed {seed}") for exp, seed in asked]
            jobs = int(cfg.get("jobs") or 1)
            got_all = (runner.ensure_all(runs_asked, jobs, Path(str(cfg.tables_dir)) / "logs" / "jobs")
                       if jobs > 1 else [runner.ensure(run, label) for run, label in runs_asked])
            for got in got_all:
                res, why = read_result(got["results"])
                if res is None:
                    warnings.append(f"{got['results']}: left out, {why}")
                else:
                    results.append(res)
            preferred: list[str] = []
        else:
            outputs = Path(str(cfg.outputs))
            if not outputs.is_dir():
                raise UserError(f"outputs={outputs} is not a folder of runs")
            results, warnings = find_results(outputs, skip=[Path(str(cfg.tables_dir))])
            expected = _expected_keys(cfg, specs, results)
            preferred = _store_results(cfg)
    runs, left_out = collect(results, specs, expected, preferred)
    warnings += left_out
    t4_runs = runs.pop(t4_exp, []) if cfg.table4.get("run", True) else []
    built = build_tables(runs, len(seeds), t4_runs, len(t4_seeds))
    budgets = OmegaConf.to_container(cfg.budgets, resolve=True) if cfg.get("budgets") else {}
    built["compute"] = compute({**runs, **({t4_exp: t4_runs} if t4_runs else {})}, budgets)
    spec = {"scale": _scale(cfg), "data_seed": cfg.data_seed, "seeds": seeds, "methods": methods,
            "table4_seeds": t4_seeds, "overrides": [str(o) for o in cfg.overrides or []], "run": bool(cfg.run)}
    files = write_tables(built, Path(str(cfg.tables_dir)), spec)
    return {"tables": built, "warnings": warnings, "files": [str(f) for f in files], "trained": runner.trained,
            "spec": spec}


def _expected_keys(cfg: DictConfig, specs: Mapping[str, Mapping], results: Sequence[Mapping]) -> dict:
    """(experiment, seed) -> the asked run's store key, for the asked experiments that compose and have results
    with a store key to check (nothing trains)."""
    known = set(known_experiments())
    slots = {(r.get("experiment"), r.get("seed")) for r in results if _sel(r, "config", "store", "key")}
    out = {}
    for exp, spec in specs.items():
        for seed in spec["seeds"]:
            if exp in known and (exp, seed) in slots:
                try:
                    out[(exp, seed)] = expected_key(compose_run(cfg, exp, seed))
                except Exception as e:  # noqa: BLE001 - then the checks without the key apply
                    log.warning("tables: cannot compose %s seed %s (%s); its runs are checked without a store key",
                                exp, seed, e)
    return out


def _store_results(cfg: DictConfig) -> list[str]:
    from ego_lightning.utils import stages as store

    root = OmegaConf.select(cfg, "paths.stage_store")
    return [r["results"] for r in store.entries(root) if r.get("results")] if root and Path(str(root)).is_dir() \
        else []


def report(out: Mapping, say: Callable[[str], None] = print) -> None:
    for w in out["warnings"]:
        say(f"warning: {w}")
    say(format_tables(out["tables"], out["spec"]))
    for f in out["files"]:
        say(f"wrote {f}")


@hydra.main(version_base="1.3", config_path="../conf", config_name="tables")
def main(cfg: DictConfig) -> None:
    from ego_lightning.utils.run import exit_on_user_error

    with exit_on_user_error():
        report(make_tables(cfg))


if __name__ == "__main__":
    set_project_root()
    sys.exit(main())
