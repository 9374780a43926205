"""Where my right hand's box is, against the trivet, at the moment the trivet starts to move: human clips vs robot.

    python scripts/contact_offsets.py [--seeds 1000 1019] [--robot-seeds 1000 1009]

For push_trivet, the interaction clip that scripts each episode (``sim.scene.script_clip``; its annotated
``my_right`` polygon and the trivet of its state) and the robot camera along an oracle + IK episode (the drawn
gripper's box and the trivet as drawn) are read at the first frame after the reach starts where the trivet has moved
(more than 0.003 of the image). Prints the box centre minus the trivet centre (fractions of the image width and
height), mean and spread over the seeds, for each source. If a human hand's box sits otherwise against what it
pushes than the robot's drawn gripper does, a perception that predicts human boxes sends the gripper off its mark.
A study, not a setting.
"""

from __future__ import annotations

import argparse

import numpy as np

from ego_lightning.sim.scene import script_clip

SIZE = (256, 144)
MOVED = 0.003


def _trivet(objects):
    return next(o for o in objects if o.kind == "trivet")


def _centre(box) -> np.ndarray:
    b = np.asarray(box, dtype=np.float64).reshape(-1)[:4]
    return np.array([(b[0] + b[2]) / 2 / SIZE[0], (b[1] + b[3]) / 2 / SIZE[1]])


def clip_offsets(seeds) -> np.ndarray:
    """(n, 2) my_right box centre minus the trivet's start, at the trivet's first move, one row per clip."""
    out = []
    for s in seeds:
        clip = script_clip("push_trivet", s, 300, SIZE)
        start = _trivet(clip.state(0).objects)
        for f in range(int(clip.info["reach_frame"]), clip.num_frames):
            now = _trivet(clip.state(f).objects)
            if abs(now.x - start.x) + abs(now.y - start.y) > MOVED:
                poly = np.asarray(clip.annotation(f).polygons["my_right"], dtype=np.float64)
                box = [poly[:, 0].min(), poly[:, 1].min(), poly[:, 0].max(), poly[:, 1].max()]
                out.append(_centre(box) - [start.x, start.y])
                break
    return np.asarray(out)


def robot_offsets(seeds) -> np.ndarray:
    """(n, 2) the drawn my_right box centre minus the trivet's start, at its first move, along oracle + IK episodes."""
    from ego_lightning.sim.baxter import Baxter
    from ego_lightning.sim.episode import run_episode
    from ego_lightning.sim.policies import IKControl, OraclePerception
    from ego_lightning.world import annotate_state

    class Drawn(OraclePerception):
        needs_frames = True  # every step drawn, so obs.drawn is the scene as the camera shows it

        def reset(self, scene):
            super().reset(scene)
            self.states = []

        def predict(self, obs):
            self.states.append(obs.drawn)
            return super().predict(obs)

    robot, out = Baxter(), []
    try:
        for s in seeds:
            rec = Drawn(30)
            run_episode(robot, "push_trivet", s, rec, IKControl(0.06), num_frames=300, image_size=SIZE)
            start = _trivet(rec.states[0].objects)
            for st in rec.states:
                now = _trivet(st.objects)
                if abs(now.x - start.x) + abs(now.y - start.y) > MOVED:
                    out.append(_centre(annotate_state(st, SIZE).boxes(SIZE)["my_right"]) - [start.x, start.y])
                    break
    finally:
        robot.close()
    return np.asarray(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs=2, default=(1000, 1019), help="clip seeds, first and last")
    ap.add_argument("--robot-seeds", type=int, nargs=2, default=(1000, 1009), help="episode seeds, first and last")
    a = ap.parse_args()
    for name, offs in (("clips", clip_offsets(range(a.seeds[0], a.seeds[1] + 1))),
                       ("robot", robot_offsets(range(a.robot_seeds[0], a.robot_seeds[1] + 1)))):
        print(f"{name}: n={len(offs)}  my_right box centre - trivet (fractions of W, H): mean "
              f"{offs.mean(0).round(3).tolist()}  std {offs.std(0).round(3).tolist()}")


if __name__ == "__main__":
    main()
