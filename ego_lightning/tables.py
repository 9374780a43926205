"""``python -m ego_lightning.tables [--outputs outputs] [--json out.json]`` — the paper's Tables I–III from runs.

Reads every ``results.json`` under ``outputs/`` (runs and sweeps), groups the future-prediction runs by
experiment (the latest run of each experiment and seed), and prints one row per method of the paper (Table I:
precision / recall / F-measure; Tables II–III: mean pixel distance, all hands / my right hand), with the no-motion
reference. Each cell is the mean over that
experiment's runs (seeds) of the per-run "mean ± std over test clips". A method without runs says "not yet":
no number is made up. A second table gives each method's gain over the no-motion reference of the same runs (each
run's reference is judged on that run's test frames), with the worst run and how many runs gain. Then the K
experiments paired by seed: first their metrics' differences, then their distances on the (frame, class) pairs that
both runs predict (from the runs' ``predictions/test.jsonl`` and the clips' boxes), since SPEC §5's distances count
each run on its own pairs and a run that finds more, harder hands pays for them there.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

# paper row label -> experiment names that produce it (SPEC §6 order)
PAPER_ROWS = (
    ("Hand-crafted representation", ("hand_crafted",)),
    ("Hands only", ("hands_only",)),
    ("SSD with future annotations¹", ("ssd_future1",)),
    ("SSD with future annotations²", ("ssd_future2",)),
    ("Deep regressor K=1", ("k1",)),
    ("Deep regressor K=5", ("k5",)),
    ("Deep regressor K=10", ("k10",)),
)
KEYS = ("precision", "recall", "f_measure", "dist_all", "dist_right")
GAIN_KEYS = {"f_measure": 1.0, "dist_all": -1.0, "dist_right": -1.0}
"""Metrics of the gain table and their sign: a gain is always "better than no motion" when positive."""


def find_results(outputs: Path) -> list[dict]:
    out = []
    for p in sorted(outputs.rglob("results.json")):
        try:
            res = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as e:
            print(f"warning: skipping unreadable {p}: {e}", file=sys.stderr)
            continue
        res["_path"], res["_mtime"] = str(p), p.stat().st_mtime
        out.append(res)
    return out


def _is_future_run(res: dict) -> bool:
    m = res.get("metrics") or {}
    return all(isinstance(m.get(k), dict) for k in KEYS) and "no_motion" in (res.get("references") or {})


def _avg(cells: list[dict]) -> dict:
    means = [c["mean"] for c in cells if c and c.get("mean") is not None]
    stds = [c["std"] for c in cells if c and c.get("std") is not None]
    if not means:
        return {"mean": None, "std": None, "runs": 0}
    return {"mean": sum(means) / len(means), "std": sum(stds) / len(stds) if stds else None, "runs": len(means)}


def build_tables(results: list[dict]) -> dict:
    latest: dict[tuple, dict] = {}  # a rerun of an (experiment, seed) supersedes the earlier one
    for r in sorted(results, key=lambda r: r.get("_mtime", 0.0)):
        if _is_future_run(r):
            latest[(str(r.get("experiment")), r.get("seed"))] = r
    by_exp: dict[str, list[dict]] = defaultdict(list)
    for (exp, _), r in latest.items():
        by_exp[exp].append(r)
    rows = {}
    for label, exps in PAPER_ROWS:
        runs = [r for e in exps for r in by_exp.get(e, [])]
        rows[label] = ({k: _avg([r["metrics"][k] for r in runs]) for k in KEYS}
                       | {"seeds": sorted({r.get("seed") for r in runs})}
                       if runs else None)
    refs = [r["references"]["no_motion"]["metrics"] for rs in by_exp.values() for r in rs]
    rows["No-motion reference"] = {k: _avg([m[k] for m in refs]) for k in KEYS} | {"seeds": []} if refs else None
    gains = {label: _gains([r for e in exps for r in by_exp.get(e, [])]) for label, exps in PAPER_ROWS}
    paired = {f"{a} vs {b}": p for a, b in PAIRED if (p := _paired(by_exp.get(a, []), by_exp.get(b, [])))}
    frames = {f"{a} vs {b}": p for a, b in PAIRED if (p := _paired_frames(by_exp.get(a, []), by_exp.get(b, [])))}
    return {"tables_i_iii": rows, "gain_over_no_motion": gains, "paired_by_seed": paired, "paired_frames": frames,
            "runs": {e: [r["_path"] for r in rs] for e, rs in by_exp.items()}}


PAIRED = (("k10", "k1"), ("k5", "k1"), ("k10", "k5"))
"""Experiments compared seed by seed: a seed's runs share the hand network, the data and the test clips."""


def _paired(runs_a: list[dict], runs_b: list[dict]) -> dict | None:
    """Per metric of :data:`GAIN_KEYS`, over the seeds both experiments ran: the signed difference a − b (positive:
    a is better) per seed, its mean and standard deviation over seeds, and in how many seeds a is better."""
    b_of = {r.get("seed"): r for r in runs_b}
    pairs = sorted(((r.get("seed"), r, b_of[r.get("seed")]) for r in runs_a if r.get("seed") in b_of),
                   key=lambda p: p[0])
    if not pairs:
        return None
    out = {}
    for key, sign in GAIN_KEYS.items():
        d = {seed: sign * (ra["metrics"][key]["mean"] - rb["metrics"][key]["mean"]) for seed, ra, rb in pairs}
        v = list(d.values())
        mean = sum(v) / len(v)
        std = math.sqrt(sum((x - mean) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else None
        out[key] = {"per_seed": d, "mean": mean, "std": std, "wins": sum(x > 0 for x in v), "seeds": len(v)}
    return out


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
        d = paired_distances(recs[0], recs[1], ("a", "b"))
        out[ra.get("seed")] = {k: {"a": v["a"]["mean"], "b": v["b"]["mean"], "n": v["a"]["n"]} for k, v in d.items()}
    return out or None


def _gains(runs: list[dict]) -> dict | None:
    """Per metric of :data:`GAIN_KEYS`: the mean over runs of (method − that run's own no-motion reference), signed
    so that positive is better, and in how many runs it is positive. Each run's reference is judged on the run's
    own test frames (a K-window starts at frame K−1), so this compares methods fairly across K."""
    out = {}
    for key, sign in GAIN_KEYS.items():
        g = [sign * (r["metrics"][key]["mean"] - r["references"]["no_motion"]["metrics"][key]["mean"]) for r in runs
             if r["metrics"][key].get("mean") is not None
             and r["references"]["no_motion"]["metrics"][key].get("mean") is not None]
        if g:
            out[key] = {"mean": sum(g) / len(g), "min": min(g), "wins": sum(v > 0 for v in g), "runs": len(g)}
    return out or None


def _cell(c: dict | None) -> str:
    if not c or c.get("mean") is None or (isinstance(c["mean"], float) and math.isnan(c["mean"])):
        return "n/a"
    return f"{c['mean']:.2f} ± {c['std']:.2f}" if c.get("std") is not None else f"{c['mean']:.2f}"


def format_tables(tables: dict) -> str:
    lines = ["Tables I-III (synthetic world; mean ± std over test clips, averaged over runs)",
             f"{'method':32s} | {'P':>15s} | {'R':>15s} | {'F':>15s} | {'dist all':>15s} | {'dist right':>15s} | runs"]
    for label, row in tables["tables_i_iii"].items():
        if row is None:
            lines.append(f"{label:32s} | {'not yet':>15s} |")
            continue
        runs = max(c["runs"] for k, c in row.items() if k in KEYS)
        lines.append(f"{label:32s} | " + " | ".join(f"{_cell(row[k]):>15s}" for k in KEYS) + f" | {runs}")
    gains = {label: g for label, g in (tables.get("gain_over_no_motion") or {}).items() if g}
    if gains:
        lines += ["", "Gain over the no-motion reference on each run's own test frames (F: method − no motion; "
                  "distances: no motion − method; positive is better): mean over runs "
                  "[worst run; runs that gain / runs]",
                  f"{'method':32s} | " + " | ".join(f"{k:>28s}" for k in GAIN_KEYS)]
        for label, g in gains.items():
            cells = [f"{g[k]['mean']:+.2f} [{g[k]['min']:+.2f}; {g[k]['wins']}/{g[k]['runs']}]" if k in g else "n/a"
                     for k in GAIN_KEYS]
            lines.append(f"{label:32s} | " + " | ".join(f"{c:>28s}" for c in cells))
    paired = tables.get("paired_by_seed") or {}
    if paired:
        lines += ["", "Paired by seed (the same hand network, data and test clips; positive: the first is better): "
                  "mean ± std over seeds [seeds where the first is better / seeds]; per seed",
                  f"{'experiments':32s} | " + " | ".join(f"{k:>40s}" for k in GAIN_KEYS)]
        for label, pr in paired.items():
            cells = []
            for k in GAIN_KEYS:
                c = pr[k]
                spread = f" ± {c['std']:.2f}" if c["std"] is not None else ""
                seeds = " ".join(f"{v:+.2f}" for v in c["per_seed"].values())
                cells.append(f"{c['mean']:+.2f}{spread} [{c['wins']}/{c['seeds']}] ({seeds})")
            lines.append(f"{label:32s} | " + " | ".join(f"{c:>40s}" for c in cells))
    frames = tables.get("paired_frames") or {}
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m ego_lightning.tables", description=__doc__)
    p.add_argument("--outputs", type=Path, default=Path("outputs"))
    p.add_argument("--json", type=Path, default=None, help="also write the tables as JSON (atomically)")
    a = p.parse_args(argv)
    if not a.outputs.is_dir():
        print(f"error: {a.outputs} is not a folder of runs", file=sys.stderr)
        return 2
    tables = build_tables(find_results(a.outputs))
    print(format_tables(tables))
    if a.json:
        from ego_lightning.utils.io import atomic_write_json

        atomic_write_json(a.json, tables)
    return 0


if __name__ == "__main__":
    sys.exit(main())
