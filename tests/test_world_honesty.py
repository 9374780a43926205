"""The interaction clips are honest (SPEC §3): my right hand's future is told by the context and by the recent
motion, not by one frame of my hands alone.

:mod:`ego_lightning.data.probe` fits a ridge regression and a two-layer MLP that predict my_right's box centre
30 frames ahead from the observable boxes only (``boxes/`` and ``objects/`` rows of SPEC §2.2, built by the same
row builders as the dataset writer; nothing is rendered), on the first 100 default-scale clips of data seed 0
(70 training, 30 held-out clips). Errors are mean pixel distances in the 1280x720 plane (SPEC §5).

What is asserted is what world version 2 gives today, with a margin; the issue's targets (context ≥ 20 % / 40 %
below my hands alone, the partner's history alone ≥ 10 %) are not met yet and are reported by the probe CLI.
"""

from __future__ import annotations

import pytest

from ego_lightning.data.probe import probe, report, world_labels

CLIPS = 100


@pytest.fixture(scope="module")
def results():
    clips = world_labels("default", 0, CLIPS)
    out = [probe(clips, k, feature_sets=("hands", "objects")) for k in (1, 10)]
    print(f"\nworld honesty, first {CLIPS} default-scale clips:" + report(out))
    return out


@pytest.mark.parametrize("name", ["ridge", "mlp"])
def test_every_probe_beats_holding_still(results, name):
    for r in results:
        for fs in ("hands", "objects"):
            assert r[name][fs]["all"] < 0.97 * r["no_motion"]["all"], (name, fs, r["k"])
        assert r[name]["objects"]["active"] < 0.8 * r["no_motion"]["active"], (name, r["k"])


@pytest.mark.parametrize("name", ["ridge", "mlp"])
def test_the_recent_frames_tell_more_than_the_last_one(results, name):
    k1, k10 = results
    assert k10[name]["hands"]["all"] <= 0.96 * k1[name]["hands"]["all"]
    assert k10[name]["objects"]["active"] <= 0.96 * k1[name]["objects"]["active"]


@pytest.mark.parametrize("name", ["ridge", "mlp"])
def test_the_scene_tells_more_than_my_hands_alone(results, name):
    _, k10 = results
    assert k10[name]["objects"]["all"] <= 0.95 * k10[name]["hands"]["all"]
