"""The KAZE object finder of the hand-crafted baseline (paper §IV-B), on frames rendered here by the world.

Fitted on a few frames of other clips (their object boxes), it must find a held-out frame's trivet from the image
alone, report none where there is none, and come back from its numpy state finding the same objects.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ego_lightning.data.synthetic import objects_of
from ego_lightning.models.kaze import KazeObjectFinder
from ego_lightning.world import make_interaction_clip

SIZE = (256, 144)  # the default scale's frames


def _frames(seed: int, task: str, times):
    ep = make_interaction_clip(seed, task, 90, SIZE)
    for t in times:
        fr = ep.frame(t)
        yield fr.image, objects_of(fr.context)


@pytest.fixture(scope="module")
def finder():
    samples = [s for seed in (1, 2, 3) for s in _frames(seed, "push_trivet", (0, 45))]
    samples += list(_frames(11, "clear_table", (0, 45)))
    return KazeObjectFinder().fit(samples)


def _inside(centre, box) -> bool:
    return box[0] <= centre[0] <= box[2] and box[1] <= centre[1] <= box[3]


@pytest.mark.parametrize("seed", [7, 9])
def test_it_finds_a_held_out_trivet_from_the_image_alone(finder, seed):
    ((image, objects),) = _frames(seed, "push_trivet", (0,))
    (truth,) = [o["box"] for o in objects if o["kind"] == "trivet"]
    trivets = [f for f in finder.find(image) if f["kind"] == "trivet"]
    assert len(trivets) == 1, trivets  # push_trivet has one trivet, and the finder reports at most one
    (t,) = trivets
    assert _inside(t["centre"], truth), (t, truth)
    assert t["matches"] >= finder.min_matches
    x1, y1, x2, y2 = t["box"]
    assert x1 < t["centre"][0] < x2 and y1 < t["centre"][1] < y2


def test_it_reports_no_trivet_where_there_is_none(finder):
    ((image, objects),) = _frames(12, "clear_table", (0,))
    assert "trivet" not in {o["kind"] for o in objects}
    assert not [f for f in finder.find(image) if f["kind"] == "trivet"]
    plain = np.random.default_rng(0).normal(128, 3, (SIZE[1], SIZE[0], 3)).clip(0, 255).astype(np.uint8)
    assert finder.find(plain) == []
    ((image, _),) = _frames(7, "push_trivet", (0,))
    assert KazeObjectFinder.from_state({**finder.state_dict()}).cluster(finder.votes(image), 10**6) == []


def test_the_state_round_trip_finds_the_same_objects(finder, tmp_path):
    np.savez(tmp_path / "kaze.npz", **finder.state_dict())
    with np.load(tmp_path / "kaze.npz", allow_pickle=False) as z:  # numpy arrays only, no pickled objects
        again = KazeObjectFinder.from_state(dict(z))
    torch.save({"kaze_finder": finder.state_dict(as_tensors=True)}, tmp_path / "kaze.ckpt")
    from_torch = KazeObjectFinder.from_state(torch.load(tmp_path / "kaze.ckpt", weights_only=True)["kaze_finder"])
    ((image, _),) = _frames(9, "push_trivet", (0,))
    want = finder.find(image)
    assert want != []
    for f in (again, from_torch):
        assert f.fitted and f.kinds == finder.kinds and f.describe() == finder.describe()
        assert f.find(image) == want


def test_it_needs_fitting_and_checks_its_input():
    with pytest.raises(RuntimeError, match="fit"):
        KazeObjectFinder().find(np.zeros((SIZE[1], SIZE[0], 3), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        KazeObjectFinder().features(np.zeros((SIZE[1], SIZE[0]), np.float32))
    with pytest.raises(ValueError, match="no KAZE keypoint"):
        KazeObjectFinder().fit([(np.zeros((SIZE[1], SIZE[0], 3), np.uint8), [{"kind": "cup", "box": [1, 1, 9, 9]}])])
