"""The partner's walk to the table (SPEC §3, world version 2): when they arrive is told by how they move.

A partner's ``progress`` (0: above the frame, 1: at the table) and horizontal position ``x`` follow keyframes
eased by minimum jerk, so the partner slows to a stop at every keyframe. One of four approaches is drawn per clip:

* ``direct``: one walk to the table, at a speed drawn per clip;
* ``hesitant``: a walk to part of the way, a stop of random length, then the rest of the way at another speed;
* ``return``: part of the way, then a turn back towards the door, then a second approach to the table;
* ``pass_by``: part of the way, then away out of view: the partner never arrives.

In ``push_trivet`` (``side_step``), a partner at the table may then step along it to another spot, while my hand
goes for the trivet: the push goes where they will stand, which one frame of a stepping partner does not tell.

Stops and turns come before :data:`GO_PROGRESS`, and my hands go for the task when a partner coming to the table
passes it (:meth:`PartnerWalk.go_frame`): a partner slowing to a stop, or turning away, at the same place and size
as one walking on, is told apart only by how they moved over the last frames, so what my hands do next follows the
partner's recent motion.

In one frame a partner at progress p looks the same whether they come, stand or go, and ``x`` moves from where
they enter towards where they will stand (``final_x``, the trivet's destination) in step with their progress, so
only the recent frames tell how soon (and whether) they arrive and where they are heading. Times are in frames at
the clip's fps; the walk is compressed, never cut, to leave my action time inside short clips.
"""

from __future__ import annotations

import numpy as np

from .motion import Path

APPROACHES = ("direct", "hesitant", "return", "pass_by")
APPROACH_P = (0.15, 0.35, 0.35, 0.15)
START_PROGRESS = 0.3
"""Where the walk starts: just above the frame, so the partner is in view for most of the approach."""
GO_PROGRESS = 0.85
"""My hands start for the partner when the partner, coming to the table, gets this far (:meth:`PartnerWalk.go_frame`);
the partner's hands come into view at about 0.45, so their approach is seen for a while before my hands go."""
TURN_PROGRESS = (0.6, 0.8)
"""Where a hesitant partner stops and where one who turns back or passes by turns: short of GO_PROGRESS."""
ACTION_SECONDS = 3.2
"""The partner's entry is drawn so that this much time is left after the walk where the clip allows."""
ACTION_ROOM = 0.42
"""At least this fraction of the clip is left after the partner's arrival (shorter walks are not stretched)."""
SIDE_STEP_P = 0.8
"""With ``side_step``: the chance that the partner, once at the table, steps along it to another spot (where they
want the trivet); my push goes to where they will stand, so while they step only their motion tells where."""
SIDE_STEP = (0.12, 0.22)
"""The side step's length (fraction of the image width), to the left or the right."""
SIDE_STEP_AFTER_GO_S = (0.5, 0.8)
"""When the step starts, after the go point (s): as my hand sets off (my reaction is 0.5 s)."""
SIDE_STEP_S = (1.0, 1.5)
"""How long the step takes (s)."""


class PartnerWalk:
    """Keyframed ``(progress, x)`` of one partner.

    ``kind``: one of :data:`APPROACHES`; ``enter``: the frame the walk starts; ``arrival``: the frame they reach
    the table (None for ``pass_by``); ``final_x``: where they reach the table and stay (for ``pass_by``, where
    they would have), the point they head for from the door; ``arrives``: True forces an
    approach that ends at the table (the robot's episodes); ``side_step``: once at the table, the partner may step
    along it (:data:`SIDE_STEP_P`) to ``stand_x``, where they then stay (``stand_x`` is ``final_x`` otherwise).
    """

    def __init__(self, rng: np.random.Generator, n: int, fps: float, arrives: bool | None = None,
                 side_step: bool = False) -> None:
        p = np.array(APPROACH_P)
        if arrives:
            p[APPROACHES.index("pass_by")] = 0.0
        self.kind = str(rng.choice(APPROACHES, p=p / p.sum()))
        sec = lambda lo, hi: float(rng.uniform(lo, hi)) * fps  # noqa: E731
        x0 = float(rng.uniform(0.30, 0.70))
        self.final_x = float(rng.uniform(0.36, 0.64))
        x_at = lambda prog: x0 + (self.final_x - x0) * prog  # noqa: E731 - x heads for final_x as they come
        # (duration of the move into the key, progress at the key, x at the key); a pause is a repeated key
        keys: list[tuple[float, float, float]] = []
        if self.kind == "direct":
            keys += [(sec(1.6, 3.6), 1.0, self.final_x)]
        elif self.kind == "hesitant":
            ph = float(rng.uniform(*TURN_PROGRESS))
            keys += [(sec(0.8, 1.8), ph, x_at(ph)), (sec(0.5, 1.5), ph, x_at(ph)), (sec(0.4, 1.2), 1.0, self.final_x)]
        elif self.kind == "return":
            ph, pr = float(rng.uniform(*TURN_PROGRESS)), float(rng.uniform(0.0, 0.45))
            keys += [(sec(0.9, 1.8), ph, x_at(ph)), (sec(0.0, 0.5), ph, x_at(ph)),
                     (sec(0.5, 1.2), pr, x_at(pr)), (sec(0.1, 0.8), pr, x_at(pr)), (sec(0.6, 1.4), 1.0, self.final_x)]
        else:  # pass_by: part of the way, then off to a side and out of view
            ph = float(rng.uniform(*TURN_PROGRESS))
            away = x_at(ph) + float(rng.choice([-1.0, 1.0]) * rng.uniform(0.05, 0.2))
            keys += [(sec(0.9, 1.9), ph, x_at(ph)), (sec(0.0, 0.6), ph, x_at(ph)), (sec(0.6, 1.4), 0.0, away)]
        walk = sum(k[0] for k in keys)
        if self.kind != "pass_by":
            room = max(0.3 * n, (1.0 - ACTION_ROOM) * n)
            if walk > room:  # a short clip: the same walk, faster
                keys = [(d * room / walk, pg, x) for d, pg, x in keys]
                walk = room
        # The partner comes in at any time that leaves my action (about 3 s) inside the clip.
        self.enter = float(rng.uniform(0.0, max(0.3 * fps, n - walk - ACTION_SECONDS * fps)))
        t = self.enter
        times, values = [0.0, t], [[START_PROGRESS, x0], [START_PROGRESS, x0]]
        for d, pg, x in keys:
            t += max(d, 1.0)
            times.append(t)
            values.append([pg, x])
        self.arrival = None if self.kind == "pass_by" else t
        self._times, self._progress = list(times), [v[0] for v in values]
        self.stand_x = self.final_x
        go = self.go_frame()
        if side_step and go is not None and float(rng.random()) < SIDE_STEP_P:
            # The step starts as my hand reaches (the go point plus my reaction and a little): the push's
            # destination is decided, and seen, while my hand is on its way to the trivet.
            step = float(rng.choice([-1.0, 1.0]) * rng.uniform(*SIDE_STEP))
            if not 0.28 <= self.final_x + step <= 0.72:
                step = -step  # towards the middle: the partner stays in view
            self.stand_x = self.final_x + step
            t = max(t, go + sec(*SIDE_STEP_AFTER_GO_S))
            times.append(t)
            values.append([1.0, self.final_x])
            t += sec(*SIDE_STEP_S)
            times.append(t)
            values.append([1.0, self.stand_x])
            self._times, self._progress = list(times), [v[0] for v in values]
        self.path = Path(times, values)

    def go_frame(self) -> float | None:
        """The frame the partner, coming to the table, passes :data:`GO_PROGRESS` (None: they never do). Stops and
        turns come before it, so a partner past it arrives."""
        ts, ps = self._times, self._progress
        for i in range(len(ts) - 1):
            p0, p1 = ps[i], ps[i + 1]
            if p0 < GO_PROGRESS <= p1:
                s = np.linspace(0.0, 1.0, 401)
                frac = s ** 3 * (10 - 15 * s + 6 * s ** 2)  # the path's minimum-jerk easing
                return ts[i] + s[int(np.argmax(p0 + (p1 - p0) * frac >= GO_PROGRESS))] * (ts[i + 1] - ts[i])
        return None

    def __call__(self, t: float) -> tuple[float, float]:
        """``(progress, x)`` at frame ``t``."""
        prog, x = self.path(t)
        return float(min(1.0, max(0.0, prog))), float(x)
