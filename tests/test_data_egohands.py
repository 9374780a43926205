"""EgoHands reader (``data.formats.egohands``) on hand-built fixtures in the official layout (independent of our
writer), and the Dataset / DataModule over it (``data.egohands``)."""

import cv2
import numpy as np
import pytest
import scipy.io

from ego_lightning.classes import HAND_CLASSES
from ego_lightning.data import egohands as eh
from ego_lightning.data.errors import DataFormatError
from ego_lightning.data.formats import egohands as fmt
from ego_lightning.utils.errors import UserError

VIDEO_FIELDS = ["video_id", "partner_video_id", "ego_viewer_id", "partner_id", "location_id", "activity_id",
                "labelled_frames"]
FRAME_FIELDS = ["frame_num", "myleft", "myright", "yourleft", "yourright"]


def build_official(root, n_videos=2, frames=((5, {"myleft": [[11, 21], [31, 21], [31, 41], [11, 41]]}),
                                             (9, {"myright": [[101, 51], [141, 61], [121, 91]],
                                                  "yourleft": [[1, 1], [20, 1], [20, 10]]})),
                   size=(160, 90), fields=VIDEO_FIELDS, write_images=True):
    """A metadata.mat exactly as scipy.io.loadmat shows the real one: struct (1, n), labelled_frames (1, m)."""
    varr = np.zeros((1, n_videos), dtype=[(f, object) for f in fields])
    for i in range(n_videos):
        vid = f"CARDS_OFFICE_B_{i}"
        for f, val in zip(fields[:6], [vid, f"CARDS_OFFICE_{i}_B", "B", str(i), "OFFICE", "CARDS"]):
            varr[0, i][f] = val
        farr = np.zeros((1, len(frames)), dtype=[(f, object) for f in FRAME_FIELDS])
        for j, (num, polys) in enumerate(frames):
            farr[0, j]["frame_num"] = np.array([[float(num)]])
            for fld in FRAME_FIELDS[1:]:
                farr[0, j][fld] = np.array(polys[fld], float) if fld in polys else np.zeros((0, 0))
        if "labelled_frames" in fields:
            varr[0, i]["labelled_frames"] = farr
        if write_images:
            for num, _ in frames:
                p = root / "_LABELLED_SAMPLES" / vid / f"frame_{num:04d}.jpg"
                p.parent.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(p), np.full((size[1], size[0], 3), 128, np.uint8))
    scipy.io.savemat(str(root / "metadata.mat"), {"video": varr})
    return root


def test_reader_returns_the_fixture_boxes(tmp_path):
    build_official(tmp_path)
    idx = fmt.EgoHandsIndex(tmp_path, split_seed=0)
    v = idx.videos[0]
    assert v.video_id == "CARDS_OFFICE_B_0" and v.partner_video_id == "CARDS_OFFICE_0_B"
    assert v.image_size == (160, 90)
    f0, f1 = v.frames
    assert f0.frame_num == 5 and f1.frame_num == 9
    # 1-based MATLAB vertices -> 0-based pixels, min/max extents
    np.testing.assert_allclose(f0.boxes, [[10, 20, 30, 40]])
    assert f0.labels.tolist() == [HAND_CLASSES.index("my_left") + 1]
    # my_right clipped to the 160x90 image; your_left from its own polygon
    np.testing.assert_allclose(f1.boxes, [[100, 50, 140, 90], [0, 0, 19, 9]])
    assert [HAND_CLASSES[i - 1] for i in f1.labels] == ["my_right", "your_left"]


def test_dataset_item_resizes_boxes_with_the_image(tmp_path):
    build_official(tmp_path)
    idx = fmt.EgoHandsIndex(tmp_path)
    ds = eh.EgoHandsFrames(idx.items("train") + idx.items("val") + idx.items("test"), image_size=(80, 45))
    img, tgt = ds[0]
    assert img.shape == (3, 45, 80) and img.dtype.__str__() == "torch.uint8"
    np.testing.assert_allclose(tgt["boxes"].numpy(), [[5, 10, 15, 20]])
    assert tgt["video_id"] == "CARDS_OFFICE_B_0" and tgt["frame_num"] == 5


def test_main_split_positions():
    s = fmt.split_videos(48, seed=0)
    assert [i + 1 for i in s["test"]] == [1, 11, 13, 20, 31, 34, 38, 44]
    assert [i + 1 for i in s["val"]] == [7, 14, 28, 47]
    assert len(s["train"]) == 36 and not set(s["train"]) & (set(s["test"]) | set(s["val"]))


def test_other_counts_get_a_seeded_split():
    a, b, c = fmt.split_videos(24, 1), fmt.split_videos(24, 1), fmt.split_videos(24, 2)
    assert a == b and a != c
    assert (len(a["test"]), len(a["val"]), len(a["train"])) == (4, 2, 18)


def test_missing_metadata(tmp_path):
    with pytest.raises(DataFormatError, match="metadata.mat"):
        fmt.load_metadata(tmp_path)


def test_corrupt_metadata(tmp_path):
    (tmp_path / "metadata.mat").write_bytes(b"MATLAB 5.0 MAT-file garbage" + bytes(200))
    with pytest.raises(DataFormatError, match="metadata.mat.*not a readable MATLAB file"):
        fmt.load_metadata(tmp_path)


def test_struct_without_expected_fields(tmp_path):
    build_official(tmp_path, fields=VIDEO_FIELDS[:-1], write_images=False)
    with pytest.raises(DataFormatError, match=r"\[video\].*labelled_frames"):
        fmt.load_metadata(tmp_path)


def test_listed_frame_missing_on_disk(tmp_path):
    build_official(tmp_path)
    missing = tmp_path / "_LABELLED_SAMPLES" / "CARDS_OFFICE_B_1" / "frame_0009.jpg"
    missing.unlink()
    with pytest.raises(DataFormatError, match="frame_0009.jpg.*missing"):
        fmt.EgoHandsIndex(tmp_path)
    idx = fmt.EgoHandsIndex(tmp_path, skip_bad=True)  # skip_bad: warn, count, go on
    assert sum(len(v.frames) for v in idx.videos) == 3
    assert idx.report["missing_frames"] == [str(missing)]


def test_undecodable_image(tmp_path):
    build_official(tmp_path)
    (tmp_path / "_LABELLED_SAMPLES" / "CARDS_OFFICE_B_0" / "frame_0005.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(DataFormatError, match="frame_0005.jpg: image does not decode"):
        fmt.EgoHandsIndex(tmp_path)


def test_bad_polygon_shape_names_the_field(tmp_path):
    build_official(tmp_path, frames=((5, {"myleft": [[1, 2, 3]]}),), write_images=False)
    with pytest.raises(DataFormatError, match=r"labelled_frames\(1\)\.myleft"):
        fmt.load_metadata(tmp_path)


def test_writer_round_trip(tmp_path):
    polys = {"my_right": np.array([[10, 20], [30, 20], [30, 50]], np.float32)}
    fmt.write_metadata(tmp_path / "metadata.mat", [
        {"video_id": "V_A", "partner_video_id": "V_B", "ego_viewer_id": "A", "partner_id": "B", "location_id": "L",
         "activity_id": "CARDS", "frames": [(31, polys), (40, {})]}])
    vids = fmt.load_metadata(tmp_path)
    assert vids[0].frames[0].frame_num == 31
    np.testing.assert_allclose(vids[0].frames[0].polygons["my_right"], polys["my_right"])
    assert vids[0].frames[1].polygons == {}
    m = scipy.io.loadmat(str(tmp_path / "metadata.mat"))
    assert m["video"].shape == (1, 1) and list(m["video"].dtype.names) == VIDEO_FIELDS
    assert m["video"][0, 0]["labelled_frames"].shape == (1, 2)


def test_future_annotations_pair_past_image_with_present_labels(tmp_path):
    build_official(tmp_path, n_videos=1, frames=((40, {"myleft": [[11, 21], [31, 41]]}),))
    allf = tmp_path / "all"
    (allf / "CARDS_OFFICE_B_0").mkdir(parents=True)
    cv2.imwrite(str(allf / "CARDS_OFFICE_B_0" / "frame_0010.jpg"), np.zeros((90, 160, 3), np.uint8))
    idx = fmt.EgoHandsIndex(tmp_path, all_frames_dir=allf)
    split = next(s for s, v in idx.split.items() if v)
    (item,) = idx.items(split, future_offset=30)
    assert item.image_path.name == "frame_0010.jpg" and item.frame_num == 40
    np.testing.assert_allclose(item.boxes, [[10, 20, 30, 40]])


def test_datamodule_batches_carry_the_annotated_boxes(tmp_path):
    build_official(tmp_path, n_videos=3)  # not 48 videos: a seeded split, each split one video
    dm = eh.EgoHandsDataModule(root=str(tmp_path), image_size=(160, 90), batch_size=2)
    dm.prepare_data()
    dm.setup()
    images, targets = next(iter(dm.test_dataloader()))
    assert images.shape == (2, 3, 90, 160) and images.dtype.is_floating_point and float(images.max()) <= 1.0
    by_frame = {t["frame_num"]: t for t in targets}
    np.testing.assert_allclose(by_frame[5]["boxes"].numpy(), [[10, 20, 30, 40]])
    np.testing.assert_allclose(by_frame[9]["boxes"].numpy(), [[100, 50, 140, 90], [0, 0, 19, 9]])
    assert [HAND_CLASSES[i - 1] for i in by_frame[9]["labels"].tolist()] == ["my_right", "your_left"]
    assert dm.generation_s == 0.0  # a given root is read, nothing generated


def test_format_errors_are_user_errors_naming_file_and_field(tmp_path):
    build_official(tmp_path, frames=((5, {"myleft": [[1, 2, 3]]}),), write_images=False)
    with pytest.raises(UserError) as info:
        fmt.load_metadata(tmp_path)
    err = info.value
    assert isinstance(err, DataFormatError) and isinstance(err, ValueError)
    assert err.path == str(tmp_path / "metadata.mat") and err.field == "video(1).labelled_frames(1).myleft"
    assert str(err).startswith(f"{tmp_path / 'metadata.mat'} [video(1).labelled_frames(1).myleft]: polygon must be")
