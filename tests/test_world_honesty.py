"""The interaction clips are honest (SPEC §3, world version 2): my right hand's future is told by the context and by
the recent motion, not by one frame of my hands alone.

:mod:`ego_lightning.data.probe` fits a ridge regression and a two-layer MLP that predict my_right's box centre
30 frames ahead from the observable boxes only (``boxes/`` and ``objects/`` rows of SPEC §2.2, built by the same
row builders as the dataset writer; nothing is rendered), on the first 200 of the default-scale clips of data seed 0
that ``make train`` writes (140 training, 60 held-out clips; the clips are drawn in order from one seeded stream, so
these are the same whatever the scale's count). Errors are mean pixel distances in the 1280x720 plane
(SPEC §5). The thresholds are the world issue's targets: (a) my hands, (b) (a) + the partner's hands, (c) (b) + the
objects, and the partner over the last K frames with my hands at frame t only.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import pytest

from ego_lightning.data.probe import probe, report, world_labels

CLIPS = 200  # the first CLIPS of the default scale's clips (`data.probe --clips 200`)


def _probe_one_thread(clips, k: int) -> dict:
    import torch

    torch.set_num_threads(1)
    return probe(clips, k)


@pytest.fixture(scope="module")
def results():
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        parts = [slice(0, CLIPS // 2), slice(CLIPS // 2, CLIPS)]
        halves = pool.map(world_labels, ["default"] * 2, [0, 0], parts)  # in order
        clips = [c for half in halves for c in half]
        assert len({c.clip_id for c in clips}) == len(clips) == CLIPS
        out = list(pool.map(_probe_one_thread, [clips, clips], [1, 10]))  # K=1 and K=10 at once
    print(f"\nworld honesty, {len(clips)} default-scale clips:" + report(out))
    return out


@pytest.mark.parametrize("name", ["ridge", "mlp"])
def test_every_probe_beats_holding_still(results, name):
    """Every probe with the scene (b, c) is ≥ 20 % below no motion; with my hands alone (a), the MLP beats it at
    every K and the ridge with K=10 (the ridge on one frame of my hands is level with no motion, 107.6 against
    107.3 px on world 2.2: one frame of my hands tells nothing linear about where they go)."""
    for r in results:
        if name == "mlp" or r["k"] > 1:
            assert r[name]["hands"]["all"] < r["no_motion"]["all"], (name, r["k"])
        for fs in ("partner", "objects"):
            assert r[name][fs]["all"] < 0.8 * r["no_motion"]["all"], (name, fs, r["k"])


@pytest.mark.parametrize("name", ["ridge", "mlp"])
def test_the_scene_tells_more_than_my_hands_alone(results, name):
    """At K=10: (b) ≥ 20 % below (a), (c) ≥ 40 % below (a)."""
    k10 = results[1][name]
    assert k10["partner"]["all"] <= 0.80 * k10["hands"]["all"]
    assert k10["objects"]["all"] <= 0.60 * k10["hands"]["all"]


@pytest.mark.parametrize("name", ["ridge", "mlp"])
def test_the_recent_frames_tell_more_than_the_last_one_while_the_task_goes_on(results, name):
    """Between the partner's entry and the end of my action, K=10 ≤ 0.85 × K=1 with (b) and with (c)."""
    k1, k10 = results
    for fs in ("partner", "objects"):
        assert k10[name][fs]["active"] <= 0.85 * k1[name][fs]["active"], fs


@pytest.mark.parametrize("name", ["ridge", "mlp"])
def test_the_partners_motion_alone_tells_when(results, name):
    """My hands at frame t only, the partner over the last K frames: K=10 ≥ 10 % below K=1 on the active windows (in
    push_trivet the partner steps along the table as my hand sets off, and the push goes where they will stand)."""
    k1, k10 = results
    assert k10[name]["partner_history"]["active"] <= 0.90 * k1[name]["partner_history"]["active"]
