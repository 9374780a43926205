"""Why clear_table fails with the oracle: each uncleared object's first hit, under variants of the demonstrator.

    python scripts/clear_table_study.py [--episodes 20] [--far 0.14] [--retreat back] [--sequential] ...

Runs Oracle perception + IK on clear_table episodes (seeds 1000…) and, per step, logs every task object and both
rods. For each object that ends uncleared it finds the first step it moved (> 3 mm) and names what moved it: its own
arm's rod, the other arm's rod (the nearer rod within the object's footprint + 4.5 cm), another object (no rod that
near), or ``off`` (it ended off the table). Prints one line per episode and object, then the success rate and the
tally.

``--plan`` starts from one of ``sim.scene.CLEAR_PLANS`` (``sequential``, the default, or ``together``, the plan
before it); ``--far``, ``--order`` and ``--sequential``/``--together`` change that plan's entries. The other variants
rewrite :func:`ego_lightning.sim.scene.sample_layout`'s clearing plan in this process only (the installed code is
unchanged): each rewrite names the source text it replaces and stops with an error if that text is gone, so the study
cannot silently run the unchanged plan. A study, not a setting: what works goes into ``sim/scene.py``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import ego_lightning.sim.episode as episode
import ego_lightning.sim.scene as scene_mod
from ego_lightning.classes import ARMS
from ego_lightning.sim.baxter import Baxter
from ego_lightning.sim.episode import DEFAULT_FRAMES
from ego_lightning.sim.policies import IKControl, OraclePerception

PLAN = """                pts += [_at((x - m - 0.04, inner), DEMO_HEIGHT), _at((x, inner), DEMO_HEIGHT),
                        _at((x, sign * SIDE_Y - sign * m + sign * plan["beyond"]), DEMO_HEIGHT),
                        _at((x - m - 0.04, sign * SIDE_Y), DEMO_HEIGHT)]"""
ORDERS = {"outer": lambda o: -abs(o.xy[1]), "inner": lambda o: abs(o.xy[1]), "near": lambda o: o.xy[0]}


def _replace(code: str, old: str, new: str, what: str) -> str:
    if old not in code:
        raise SystemExit(f"clear_table_study: {what}: the text it rewrites is no longer in sim/scene.py")
    return code.replace(old, new)


def patched_layout(args):
    """``sample_layout`` with the clearing plan rewritten as ``args`` say."""
    code = Path(scene_mod.__file__).read_text()
    ahead = args.ahead
    end_y = 'sign * SIDE_Y - sign * m + sign * plan["beyond"]'
    retreat_y = end_y if args.retreat == "back" else "sign * SIDE_Y"
    plan = ("                pts += [_at((x - m - 0.04, inner), DEMO_HEIGHT), "
            f"_at((x + {ahead}, inner), DEMO_HEIGHT),\n"
            f"                        _at((x + {ahead}, {end_y}), DEMO_HEIGHT),\n"
            f"                        _at((x - m - 0.04, {retreat_y}), DEMO_HEIGHT)]")
    if args.side_first:
        plan = ("                if not pts:\n"
                "                    pts.append(_at((x - m - 0.04, sign * SIDE_Y), DEMO_HEIGHT))\n" + plan)
    code = _replace(code, PLAN, plan, "the plan per object")
    if args.yaw is not None:
        code = _replace(code, "float(rng.uniform(-0.5, 0.5))", f"float(rng.uniform(-{args.yaw}, {args.yaw}))", "--yaw")
    if args.space is not None:
        code = _replace(code, "np.linalg.norm(xy - q) > 0.13", f"np.linalg.norm(xy - q) > {args.space}", "--space")
    if args.max_objects is not None:
        code = _replace(code, "n = int(rng.integers(2, 5))", f"n = int(rng.integers(2, {args.max_objects + 1}))",
                        "--max-objects")
    if args.margin is not None:
        code = _replace(code, "CLEAR_MARGIN = 0.04\n", f"CLEAR_MARGIN = {args.margin}\n", "--margin")
    if args.rod is not None:
        code = _replace(code, "ROD_RADIUS = 0.025\n", f"ROD_RADIUS = {args.rod}\n", "--rod")
        scene_mod.ROD_RADIUS = args.rod  # the rods TaskScene adds
    entry = dict(scene_mod.CLEAR_PLANS[args.plan])
    if args.far is not None:
        entry["beyond"] = args.far
    if args.order is not None:
        entry["order"] = ORDERS[args.order]
    if args.sequential is not None:
        entry["sequential"] = args.sequential
    ns = dict(scene_mod.__dict__)
    exec(compile(code, scene_mod.__file__, "exec"), ns)
    ns["CLEAR_PLANS"][args.plan] = entry  # this process's copy of the plans
    layout = ns["sample_layout"]
    return lambda *a, **kw: layout(*a, **{**kw, "clear_plan": args.plan})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--frames", type=int, default=DEFAULT_FRAMES["clear_table"], help="episode length (control steps)")
    editable = sorted(p for p, entry in scene_mod.CLEAR_PLANS.items() if entry)  # not ``clips``: no entries to edit
    ap.add_argument("--plan", choices=editable, default=scene_mod.DEFAULT_CLEAR_PLAN, help="the plan to start from")
    ap.add_argument("--far", type=float, default=None, help="the push's end beyond the side line (m)")
    ap.add_argument("--ahead", type=float, default=0.0, help="the push line ahead of the object's centre (m)")
    ap.add_argument("--retreat", choices=["side", "back"], default="side",
                    help="side: back to the side line (today); back: straight back from the push's end")
    ap.add_argument("--side-first", action="store_true", help="reach the first object from the side line")
    ap.add_argument("--order", choices=sorted(ORDERS), default=None, help="which object of a side first")
    ap.add_argument("--yaw", type=float, default=None, help="boxes' and books' yaw within ±this (rad; 0.5 today)")
    ap.add_argument("--space", type=float, default=None, help="objects at least this far apart (m; 0.13 today)")
    ap.add_argument("--max-objects", type=int, default=None, help="at most this many objects (4 today)")
    ap.add_argument("--sequential", action="store_true", default=None,
                    help="the left arm starts when the right is done")
    ap.add_argument("--together", dest="sequential", action="store_false", help="both arms at once")
    ap.add_argument("--margin", type=float, default=None, help="CLEAR_MARGIN (m; 0.04 today)")
    ap.add_argument("--rod", type=float, default=None, help="the push rod's radius (m; 0.025 today)")
    args = ap.parse_args(argv)

    episode.sample_layout = patched_layout(args)
    log: list = []
    step = scene_mod.TaskScene.step

    def logged_step(self, targets):
        step(self, targets)
        log.append(([self.object_xy(o) for o in self.layout.objects],
                    {a: self.robot.gripper_position(a)[:2] for a in ARMS}))

    scene_mod.TaskScene.step = logged_step
    robot = Baxter()
    tally: dict[str, int] = {}
    wins = 0
    try:
        for s in range(args.seed, args.seed + args.episodes):
            log.clear()
            r = episode.run_episode(robot, "clear_table", s, OraclePerception(30), IKControl(0.06),
                                    num_frames=args.frames)
            wins += int(r.scores["success"])
            print(f"seed {s}: cleared {r.scores['cleared_fraction']:.2f}")
            for i, o in enumerate(r.objects):
                if o["cleared"]:
                    continue
                path = np.array([entry[0][i] for entry in log])
                moved = np.linalg.norm(path - path[0], axis=1) > 0.003
                own = "left" if o["start_xy"][1] > 0 else "right"
                cause = "unmoved"
                if moved.any():
                    t0 = int(np.argmax(moved))
                    dist = {a: float(np.linalg.norm(log[t0][1][a] - path[max(t0 - 1, 0)])) for a in ARMS}
                    near = min(dist, key=dist.get)
                    cause = ("by-object" if dist[near] > o["footprint_m"] + 0.045
                             else "own-arm" if near == own else "other-arm")
                if not o["on_table"]:
                    cause = "off"
                tally[cause] = tally.get(cause, 0) + 1
                print(f"  {o['kind']:5s} {o['start_xy']} -> {o['end_xy']}: {cause}")
    finally:
        robot.close()
    print(f"success {wins}/{args.episodes} ({wins / args.episodes:.2f}); uncleared objects by first hit: {tally}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
