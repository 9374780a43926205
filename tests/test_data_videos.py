"""Interaction videos: index, decoding (mp4 and frame folders) and window indices (``data.formats.videos``),
windows and their targets (``data.videos``), bad input."""

import cv2
import numpy as np
import pytest

from ego_lightning.data import videos as vd
from ego_lightning.data.errors import DataFormatError
from ego_lightning.data.formats import videos as vf


def frame_value(t):
    return (t * 7) % 250


def make_folder(root, clips=(("a", 50, "mp4"), ("b", 45, "frames"), ("short", 20, "mp4")), size=(64, 48)):
    (root / "clips").mkdir(parents=True)
    (root / "boxes").mkdir()
    rows = ["clip_id,task,fps,num_frames"]
    for cid, n, fmt in clips:
        rows.append(f"{cid},push_trivet,30,{n}")
        frames = [np.full((size[1], size[0], 3), frame_value(t), np.uint8) for t in range(n)]
        if fmt == "mp4":
            w = cv2.VideoWriter(str(root / "clips" / f"{cid}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30, size)
            for f in frames:
                w.write(f)
            w.release()
        else:
            (root / "clips" / cid).mkdir()
            for t, f in enumerate(frames):
                cv2.imwrite(str(root / "clips" / cid / f"frame_{t:06d}.jpg"), f)
        (root / "boxes" / f"{cid}.csv").write_text("frame,hand,x1,y1,x2,y2\n3,my_right,1,2,10,20\n")
    (root / "index.csv").write_text("\n".join(rows) + "\n")
    return root


@pytest.mark.parametrize("k,delta", [(1, 30), (5, 30), (10, 30), (3, 0)])
def test_window_indices_follow_the_paper(k, delta):
    w = vf.window_indices(50, k, delta)
    inputs, target = w[0]
    assert inputs == list(range(0, k)) and target == k - 1 + delta  # t-K+1 ... t, target t+Δ
    inputs, target = w[-1]
    assert target == 49 and inputs[-1] == 49 - delta
    assert len(w) == 50 - (k - 1) - delta
    assert all(inp == list(range(inp[0], inp[0] + k)) for inp, _ in w)


def test_window_start_reading_of_the_authors_code():
    w = vf.window_indices(50, 10, 30, delta_from="window_start")
    assert w[0] == (list(range(10)), 30) and w[-1][1] == 49


def test_too_short_clip_gives_no_window():
    assert vf.window_indices(39, 10, 30) == [] and len(vf.window_indices(40, 10, 30)) == 1


@pytest.mark.parametrize("k,delta,delta_from,first", [(10, 30, "window_end", 0), (1, 30, "window_end", 9),
                                                      (10, 30, "window_end", 20), (10, 30, "window_start", 0),
                                                      (5, 3, "window_start", 9)])
def test_frames_needed_is_the_shortest_clip_with_a_window(k, delta, delta_from, first):
    """The count the "too short" messages name: one frame fewer gives no window."""
    need = vf.frames_needed(k, delta, delta_from, first)
    assert len(vf.window_indices(need, k, delta, delta_from=delta_from, first_frame=first)) == 1
    assert vf.window_indices(need - 1, k, delta, delta_from=delta_from, first_frame=first) == []


def test_windows_decode_the_right_frames(tmp_path, caplog):
    root = make_folder(tmp_path)
    videos = vf.InteractionVideos(root, image_size=(32, 24), cache_dir=tmp_path / "cache")
    with caplog.at_level("WARNING"):
        ds = vd.FrameWindows(videos, ["a", "b", "short"], k=10, delta=15)
    assert ds.skipped == ["short"] and "skipped 1 of 3 clips shorter than" in caplog.text
    assert len(ds) == (50 - 9 - 15) + (45 - 9 - 15)
    item = ds[3]
    assert item["clip_id"] == "a" and item["frame"] == 12 and item["target_frame"] == 27
    assert item["frames"].shape == (10, 3, 24, 32) and item["target"].shape == (3, 24, 32)
    # the pixel values identify the frames (lossy codecs: within a few levels)
    got = item["frames"].float().mean(dim=(1, 2, 3)).numpy()
    np.testing.assert_allclose(got, [frame_value(t) for t in range(3, 13)], atol=4)
    assert abs(item["target"].float().mean().item() - frame_value(27)) < 4
    last = ds[len(ds) - 1]  # a frame-folder clip
    assert last["clip_id"] == "b" and last["target_frame"] == 44
    assert abs(last["target"].float().mean().item() - frame_value(44)) < 4
    # the mp4 was decoded once into a memory-mapped cache
    assert len(list((tmp_path / "cache").glob("a-*.u8"))) == 1 and len(list((tmp_path / "cache").glob("a-*.json"))) == 1


def test_no_usable_clip_is_an_error(tmp_path):
    root = make_folder(tmp_path, clips=(("short", 20, "mp4"),))
    with pytest.raises(ValueError, match="no clip .* has the 40 frames a window needs"):
        vd.FrameWindows(vf.InteractionVideos(root), ["short"], k=10, delta=30)


def test_boxes_csv(tmp_path):
    root = make_folder(tmp_path)
    assert vf.InteractionVideos(root).boxes("a") == {3: [{"hand": "my_right", "box": [1.0, 2.0, 10.0, 20.0]}]}
    (root / "boxes" / "a.csv").write_text("frame,hand,x1,y1,x2\n")
    with pytest.raises(DataFormatError, match=r"a.csv \[y2\]: missing columns"):
        vf.read_boxes(root / "boxes" / "a.csv")


def test_undecodable_video_names_the_file(tmp_path):
    root = make_folder(tmp_path)
    (root / "clips" / "a.mp4").write_bytes(b"\x00" * 1000)
    videos = vf.InteractionVideos(root, cache_dir=tmp_path / "cache")
    with pytest.raises(DataFormatError, match="a.mp4"):
        videos.frames("a")[0]


def test_index_missing_column_and_missing_clip(tmp_path):
    root = make_folder(tmp_path)
    (root / "index.csv").write_text("clip_id,task,fps\na,push_trivet,30\n")
    with pytest.raises(DataFormatError, match=r"index.csv \[num_frames\]"):
        vf.read_index(root)
    (root / "index.csv").write_text("clip_id,task,fps,num_frames\na,push_trivet,30,50\nghost,clear_table,30,50\n")
    with pytest.raises(DataFormatError, match="ghost.mp4.*no video file"):
        vf.InteractionVideos(root)
    assert list(vf.InteractionVideos(root, skip_bad=True).clips) == ["a"]


def test_split_is_seeded_and_disjoint():
    ids = [f"c{i:02d}" for i in range(47)]
    s = vf.split_clips(ids, 15, 4, seed=0)
    assert (len(s["train"]), len(s["val"]), len(s["test"])) == (28, 4, 15)
    assert s == vf.split_clips(ids, 15, 4, seed=0) and s != vf.split_clips(ids, 15, 4, seed=1)
    assert not set(s["test"]) & set(s["train"]) and not set(s["val"]) & set(s["train"])


def test_datamodule_splits_clips_into_windows(tmp_path):
    root = make_folder(tmp_path, clips=tuple((f"c{i}", 40, "frames") for i in range(5)))
    dm = vd.InteractionVideoDataModule(root=str(root), k=5, delta=10, image_size=(32, 24), n_test=1, n_val=1,
                                       batch_size=4, cache_dir=str(tmp_path / "cache"))
    dm.setup()
    assert sorted(c for ids in dm.split.values() for c in ids) == [f"c{i}" for i in range(5)]
    assert {s: len(ids) for s, ids in dm.split.items()} == {"train": 3, "val": 1, "test": 1}
    assert len(dm.datasets["test"]) == 40 - 4 - 10
    batch = next(iter(dm.test_dataloader()))
    assert batch["frames"].shape == (4, 5, 3, 24, 32) and batch["target"].shape == (4, 3, 24, 32)
    assert batch["frame"].tolist() == [4, 5, 6, 7] and batch["target_frame"].tolist() == [14, 15, 16, 17]
    np.testing.assert_allclose(batch["target"].float().mean(dim=(1, 2, 3)).numpy(),
                               [frame_value(t) for t in range(14, 18)], atol=4)
