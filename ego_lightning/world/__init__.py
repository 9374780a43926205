"""The seeded synthetic egocentric world (SPEC §3).

One renderer (:func:`render_state`) draws a first-person table-top scene from a :class:`SceneState`;
scripted interaction clips (:func:`make_interaction_clip`) and EgoHands-like videos
(:func:`make_egohands_video`) are :class:`Episode` objects whose frames are pure functions of the frame
index: ``annotation(t)`` gives exact hand polygons without drawing, ``frame(t)`` adds the picture.
"""

from .annotation import Annotation, RenderedFrame
from .egohands import make_egohands_video
from .episode import Episode
from .looks import ACTIVITIES, LOCATIONS
from .render import annotate_state, render_state
from .state import (
    OBJECT_KINDS,
    CameraState,
    HandPose,
    PartnerState,
    SceneObject,
    SceneState,
    TableLook,
    unit_px,
)
from .tasks import make_interaction_clip

EGOHANDS_VERSION: str = "world-1"
"""Bump whenever the EgoHands-like videos' bytes change (pictures or labels; :func:`make_egohands_video`, or the
renderer it shares): it keys the cached EgoHands-like set, and so the hand networks trained on it."""

CLIPS_VERSION: str = "world-2.6"
"""Version 2 (SPEC §3): the partner's walk varies (direct, hesitant, turning back, passing by) and heads for where
they will stand; my hands go when a coming partner passes the go point, and keep one pace in seconds. 2.1:
stops and turns come before the go point (no reach given up half way, no waiting with a
hand on the object), no walk along the table's edge after arriving (the trivet goes where the partner headed), the
cleared objects go to a fixed place beside them, my hands rest in a narrower band. 2.2: in push_trivet the partner,
at the table, steps along it (p 0.8) as my hand sets off, and the trivet goes where they then stand: the step starts
after the go point, so it is seen before the push, and only the recent frames tell which way it goes. Bump whenever
the interaction clips' bytes change (pictures or boxes; :func:`make_interaction_clip`, or the renderer it shares):
it keys the cached interaction videos. 2.3: in push_trivet my palm pushes from behind the trivet on the line from
its destination through its centre (``_push_grip``), no longer straight below it whatever the way: the robot's rod,
pushing what r learnt from these clips, slid the trivet off sideways (an oracle pushing from below, as the 2.2
hand did, pushes 2 of the 20 episodes 1000-1019: ``sim.push_contact``). The names world-2.4 (a run-up before the
push, commit f40a808) and world-2.5 (clear_table swept from each object's centre side, 976e894) were tried and
reverted, as neither helped the robot (docs/figures.md, "The run-up" and "Clearing from the centre side"); caches of
both exist, so the next version after them is 2.6. 2.6: in clear_table my hand sweeps each object out from its
centre side as the robot's rod must, to 0.24 of the width from the centre, the robot's scale
(``tasks.CLEAR_SWEEP``): 2.3's hand went to just below an object and carried it sideways to 0.125 / 0.875 of the
width, which the robot's rod, led along that path, cannot do (``sim.clear_plan=clips``: 0 of 20 episodes cleared).
The name world-2.7 (my hands sometimes late or stopping part of the way, and catching up with their schedule, commit
911e6fd) was tried and reverted, as it did not help the robot (docs/figures.md, "Off the schedule"). So was
world-2.8 (in half the push clips my reach and push 1.3-2 times slower, not caught up, commit 83e77d2;
docs/figures.md, "A slower push"). So was world-2.9 (my palm resting 0.3-0.45 s behind the trivet before it pushes,
commit c164cc4: it lifted a perfect-eyed learner of the clips from 18 to 26 of 40 pushes, and r not at all;
docs/figures.md, "The ceiling of a learner of the clips"); the next version after them is 2.10."""

PARTNER_VERSION: str = "world-2.2"
"""The part of the clips the robot's episodes take (``ego_lightning.sim.scene.script_clip``): the partner's script
and look, the objects' looks and my hands' timing (the reach frame). Bump when these change; 2.3 changed only my
hand's path (the robot-camera frames regenerate byte for byte). It keys the labelled robot-camera frames, and so the
hand networks trained on them."""

GENERATOR_VERSION: str = (
    EGOHANDS_VERSION if EGOHANDS_VERSION == CLIPS_VERSION else f"{EGOHANDS_VERSION}+{CLIPS_VERSION}"
)
"""Both generators' versions in one string (changes when either does), for callers that name the world as a whole;
the data cache reads the per-kind constants above."""

__all__ = [
    "ACTIVITIES",
    "CLIPS_VERSION",
    "PARTNER_VERSION",
    "EGOHANDS_VERSION",
    "GENERATOR_VERSION",
    "LOCATIONS",
    "OBJECT_KINDS",
    "Annotation",
    "CameraState",
    "Episode",
    "HandPose",
    "PartnerState",
    "RenderedFrame",
    "SceneObject",
    "SceneState",
    "TableLook",
    "annotate_state",
    "make_egohands_video",
    "make_interaction_clip",
    "render_state",
    "unit_px",
]
