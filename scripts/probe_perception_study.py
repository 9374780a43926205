"""The ceiling of a learner of the clips: the world probe's predictor as the perception, on the robot's drawn boxes.

    python scripts/probe_perception_study.py [--clips 400] [--k 10] [--probe mlp|ridge] [--inputs objects]
        [--seed 1000 --episodes 20] [--follow on_time] [--task push_trivet]
    python scripts/probe_perception_study.py --tally <rollout results.json> ...
    python scripts/probe_perception_study.py --move-length [--seed 5000 --episodes 20]

``python -m ego_lightning.data.probe`` fits predictors of my right hand 30 frames ahead on the interaction clips'
boxes (hands and objects, no pixels). Here one of them (default: the MLP on the ``objects`` inputs at K=10, the best
of the probe's table) is fitted on all ``--clips`` clips of the default scale and then run in closed loop: at every
robot step it reads the boxes the robot camera's frame would be labelled with (``annotate_state`` of the drawn scene:
ground truth, no detector, no g, no r), builds the probe's inputs over the last K steps exactly as on a clip, and
predicts my right hand's move; the goal is the gripper's own projection plus that move. Control is IK, the episode
settings are ``conf/sim/default.yaml``'s.

A perception that sees every box perfectly and predicts as well as the clips' boxes allow: if it cannot push the
trivet, no r trained on these clips can; if it can, r's own errors (seeing, and reading the future from maps) are what
is left. A study, not a perception of the product: it reads the drawn scene's labels.

push_trivet episodes are also tallied by their *turn* (:func:`push_turn_deg`): the angle between the gripper's way
from its rest to the trivet and the trivet's way to its destination. ``--tally`` does that for the episodes of
``python -m ego_lightning.rollout`` runs (their ``results.json``), so any perception can be put beside this one.
"""

from __future__ import annotations

import argparse

import numpy as np
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ego_lightning.classes import HAND_CLASSES
from ego_lightning.config import CONF_DIR
from ego_lightning.data import probe as pr
from ego_lightning.data.synthetic import _boxes_of, objects_of
from ego_lightning.sim.baxter import Baxter
from ego_lightning.sim.camera import baxter_head_camera
from ego_lightning.sim.evaluate import EpisodeSettings, evaluate
from ego_lightning.sim.policies import IKControl
from ego_lightning.sim.robot_camera import scene_state
from ego_lightning.sim.scene import REST_XY, sample_layout, script_clip
from ego_lightning.world import annotate_state

R = HAND_CLASSES.index("my_right")
SIZE = (256, 144)  # the default scale's clips (and scripts/push_window_study.py's)


class ProbePerception:
    """The probe's predictor on the drawn scene's boxes (see the module docstring)."""

    name = "probe"
    needs_frames = False

    def __init__(self, predict, k: int, inputs: str, size: tuple[int, int]):
        self.predict_move, self.k, self.inputs, self.size = predict, int(k), inputs, size

    def reset(self, scene) -> None:
        self.scene = scene
        self.boxes: dict[int, list] = {}
        self.objects: dict[int, list] = {}

    def predict(self, obs):
        state = scene_state(self.scene, obs.t, self.size)
        ann = annotate_state(state, self.size)
        self.boxes[obs.t], self.objects[obs.t] = _boxes_of(ann.polygons, self.size), objects_of(ann.context)
        if obs.t < self.k - 1:
            return {}
        t0 = obs.t - self.k + 1
        n = self.k
        labels = pr.labels_from_rows("robot", self.scene.layout.task, n,
                                     {t - t0: self.boxes[t] for t in range(t0, obs.t + 1)},
                                     {t - t0: self.objects[t] for t in range(t0, obs.t + 1)}, self.size)
        for t in list(self.boxes):
            if t <= obs.t - self.k:
                del self.boxes[t], self.objects[t]
        if not labels.hands[-1, R, 4]:
            return {}
        move = self.predict_move(pr.window_features(labels, n - 1, self.k)[self.inputs][None])[0]
        return {"right": obs.gripper_px["right"] + move}  # the probe's pixels are 1280x720, as gripper_px


def fit_clamped(w: pr.Windows, probe: str, inputs: str):
    """The probe's ``probe`` fitted on the ``inputs`` rows of windows ``w``; its inputs clamped to their range there:
    some never vary in the clips (the robot's push table has the trivet alone, every clip has more objects), and an
    MLP's untrained weights on such an input blow up."""
    x = w.features[inputs]
    lo, hi = x.min(0), x.max(0)
    fitted = (pr.fit_mlp if probe == "mlp" else pr.fit_ridge)(x, w.target, w.clip)
    return lambda rows: fitted(np.clip(rows, lo, hi))


def push_turn_deg(seed: int, s: EpisodeSettings) -> float:
    """push_trivet episode ``seed``: the angle (degrees) between the right gripper's way from its rest to the trivet
    and the trivet's way to its destination. 0: the push goes on along the reach; 90: it turns square to it, so the
    gripper must come round the trivet to get behind it."""
    lay = sample_layout("push_trivet", seed, s.frames["push_trivet"], baxter_head_camera().resized(1280, 720),
                        s.image_size)
    t = np.asarray(lay.objects[0].xy)
    reach, push = t - np.asarray(REST_XY["right"]), lay.dest - t
    return float(np.degrees(np.arccos(np.dot(reach, push) / np.linalg.norm(reach) / np.linalg.norm(push))))


TURN_BINS = (0, 30, 50, 70, 180)


def turn_tally(outcomes: dict[int, float], turns: dict[int, float]) -> str:
    """push_trivet successes by turn bin, from ``{episode seed: success}`` and ``{episode seed: turn}``
    (:func:`push_turn_deg`)."""
    parts = []
    for lo, hi in zip(TURN_BINS[:-1], TURN_BINS[1:]):
        sel = [seed for seed in outcomes if lo <= turns[seed] < hi]
        parts.append(f"turn [{lo}, {hi}) deg: {sum(int(outcomes[x]) for x in sel)}/{len(sel)}")
    return "; ".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", type=int, default=400)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--probe", choices=pr.PROBES, default="mlp")
    ap.add_argument("--inputs", choices=pr.FEATURE_SETS, default="objects")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--follow", nargs="+", default=["on_time"])
    ap.add_argument("--task", default="push_trivet")
    ap.add_argument("--sim", nargs="*", default=[], metavar="KEY=VALUE",
                    help="episode settings over conf/sim/default.yaml's, e.g. lead=20 alpha=0.2")
    ap.add_argument("--tally", nargs="+", default=None, metavar="RESULTS_JSON",
                    help="run nothing: tally the push_trivet episodes of these rollout results.json files by turn")
    ap.add_argument("--gain", type=float, default=1.0,
                    help="scale the predicted move by this (a move that falls short, lengthened)")
    ap.add_argument("--move-length", action="store_true",
                    help="run nothing: fit on the probe's train clips and print the predicted move's length along the "
                         "true one and its direction, where the hand moves more than 60 px, on the held-out clips and "
                         "on the push windows of the clips scripting episodes --seed.. (scripts/push_window_study.py's "
                         "windows and measures for r)")
    ap.add_argument("--rod", type=float, default=None,
                    help="the push rods' radius (m; 0.025 in the product): a study of a wider pusher")
    args = ap.parse_args()
    if args.rod is not None:
        import ego_lightning.sim.scene as scene_mod

        scene_mod.ROD_RADIUS = args.rod  # read by sample_layout (the demonstrator's stand-off) and TaskScene's rods
    if args.tally:
        import json

        outcomes = {e["seed"]: e["success"] for path in args.tally
                    for e in json.load(open(path))["extra"]["episodes"] if e["task"] == "push_trivet"}
        s = EpisodeSettings()
        turns = {seed: push_turn_deg(seed, s) for seed in outcomes}
        print(f"{int(sum(outcomes.values()))}/{len(outcomes)} pushed; {turn_tally(outcomes, turns)}")
        return
    clips = pr.world_labels("default", 0, args.clips)
    if args.move_length:
        train, test = pr.split(clips)
        tr, te = pr.windows(train, args.k), pr.windows(test, args.k)
        fitted = fit_clamped(tr, args.probe, args.inputs)
        pred = fitted(te.features[args.inputs])
        # the push windows of the clips that script episodes seed.. (scripts/push_window_study.py's windows)
        rows, moves = [], []
        for seed in range(args.seed, args.seed + args.episodes):
            ep = script_clip("push_trivet", seed, 300, SIZE)
            c = pr.episode_labels(f"script_{seed}", "push_trivet", ep, SIZE)
            reach = int(ep.info["reach_frame"])
            for t in range(reach - 10, reach + 31, 5):
                later = t + pr.DELTA
                if later < ep.num_frames and t >= args.k - 1 and c.hands[t, R, 4] and c.hands[later, R, 4]:
                    rows.append(pr.window_features(c, t, args.k)[args.inputs])
                    moves.append(c.hands[later, R, :2] - c.hands[t, R, :2])
        push = fitted(np.array(rows))
        for span, truth, guess in (("held-out clips'", te.target, pred),
                                   (f"push windows of the clips scripting {args.seed}-{args.seed + args.episodes - 1}",
                                    np.array(moves), push)):
            moving = np.linalg.norm(truth, axis=1) > 60
            d, e = truth[moving], guess[moving]
            big = np.linalg.norm(e, axis=1) > 20
            cos = (d[big] * e[big]).sum(1) / np.linalg.norm(d[big], axis=1) / np.linalg.norm(e[big], axis=1)
            print(f"{args.probe} on {args.inputs}, K={args.k}, fitted on {len(train)} clips; {span} windows where the "
                  f"hand moves > 60 px (n={int(moving.sum())}): the predicted move's length along the true one "
                  f"{(d * e).sum() / (d * d).sum():.2f} of it; direction cosine mean {cos.mean():.2f}, < 0 in "
                  f"{np.mean(cos < 0):.2f} (n={len(cos)}); {np.linalg.norm(e - d, axis=1).mean():.1f} px from the "
                  f"truth (no motion {np.linalg.norm(d, axis=1).mean():.1f})")
        return
    w = pr.windows(clips, args.k)
    fitted = fit_clamped(w, args.probe, args.inputs)
    predict = lambda rows: args.gain * fitted(rows)  # noqa: E731
    err = np.linalg.norm(fitted(w.features[args.inputs]) - w.target, axis=1)
    print(f"{args.probe} on {args.inputs}, K={args.k}: fitted on {len(w.target)} windows of {len(clips)} clips "
          f"(training error {err.mean():.1f} px, active {err[w.active].mean():.1f}; no motion "
          f"{np.linalg.norm(w.target, axis=1).mean():.1f})", flush=True)
    robot = Baxter()
    for follow in args.follow:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="rollout", overrides=[f"sim.follow={follow}"] + [f"sim.{kv}" for kv in args.sim])
        s = EpisodeSettings.of(OmegaConf.to_container(cfg.sim, resolve=True))
        perception = ProbePerception(predict, args.k, args.inputs, s.image_size)
        _, records, _ = evaluate(perception, IKControl(s.ik_plane_height), [args.task], args.episodes, args.seed, s,
                                 robot=robot)
        key = "trivet_progress_cm" if args.task == "push_trivet" else "cleared_fraction"
        outcomes = {r["seed"]: r["success"] for r in records}
        turns = {seed: push_turn_deg(seed, s) for seed in outcomes} if args.task == "push_trivet" else {}
        for r in records:
            turn = f", turn {turns[r['seed']]:.0f} deg" if turns else ""
            print(f"  seed {r['seed']}: success {r['success']:.0f}, {key} {r[key]:+.2f}, "
                  f"path {r['hand_path_error_px']:.1f} px{turn}", flush=True)
        tally = f"; {turn_tally(outcomes, turns)}" if turns else ""
        path = np.mean([r["hand_path_error_px"] for r in records])
        print(f"follow={follow}: {int(sum(outcomes.values()))}/{args.episodes} succeeded, mean "
              f"{np.mean([r[key] for r in records]):+.2f}, path {path:.1f} px{tally}", flush=True)

if __name__ == "__main__":
    main()
