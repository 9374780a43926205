"""generate -> load -> stats round trip for all four kinds; determinism; atomic, cached generation keyed per kind;
the format modules' independence from torch; the CLI."""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _pipeline import run_main
from omegaconf import OmegaConf

from ego_lightning.classes import HAND_CLASSES
from ego_lightning.config import load_scale
from ego_lightning.data import inspect as ins
from ego_lightning.data import robot_logs as rl
from ego_lightning.data import synthetic
from ego_lightning.data.errors import DataFormatError
from ego_lightning.data.formats import egohands as eh
from ego_lightning.data.formats import videos as vd

TINY = load_scale("tiny")


def tree_digest(folder: Path) -> str:
    h = hashlib.sha1()
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(folder)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def test_egohands_round_trip(tiny_data):
    root = tiny_data / "egohands"
    idx = eh.EgoHandsIndex(root)
    assert len(idx.videos) == 48
    assert all(len(v.frames) == TINY.egohands.frames_per_video for v in idx.videos)
    assert idx.videos[0].image_size == tuple(TINY.image_size)
    s = ins.stats_egohands(root)
    assert s["videos"] == 48 and s["frames"] == 48 * TINY.egohands.frames_per_video
    assert s["split"] == "MainSplit" and s["split_videos"] == {"train": 36, "val": 4, "test": 8}
    assert all(s["boxes_per_class"][c] > 0 for c in HAND_CLASSES) and not s["missing_files"]
    # boxes equal the extents of the polygons written to polygons.mat beside the frames
    import scipy.io

    v = idx.videos[5]
    polys = scipy.io.loadmat(str(root / eh.LABELLED_DIR / v.video_id / "polygons.mat"))["polygons"]
    assert polys.shape == (1, TINY.egohands.frames_per_video)
    fr = v.frames[0]
    for box, lab in zip(fr.boxes, fr.labels):
        p = np.asarray(polys[0, 0][["myleft", "myright", "yourleft", "yourright"][lab - 1]], float) - 1
        exp = eh.polygon_to_box(p.astype(np.float32), v.image_size)
        np.testing.assert_allclose(box, exp, atol=1e-4)
    # the future-annotation frames (f - 30) exist for every labelled frame
    for fr in v.frames:
        assert (root / "all_frames" / v.video_id / eh.FRAME_NAME.format(fr.frame_num - 30)).is_file()


def test_videos_round_trip(tiny_data):
    root = tiny_data / "videos"
    clips = vd.read_index(root)
    assert len(clips) == TINY.videos.clips and {c.task for c in clips} == {"clear_table", "push_trivet"}
    lo, hi = TINY.videos.clip_frames
    assert all(lo <= c.num_frames <= hi for c in clips)
    videos = vd.InteractionVideos(root)
    frames = videos.frames(clips[0].clip_id)
    assert frames[0].shape == (TINY.image_size[1], TINY.image_size[0], 3)
    assert len(frames.decode_all()) == clips[0].num_frames  # the mp4 holds every frame the index lists
    boxes = videos.boxes(clips[0].clip_id)
    assert set(boxes) == set(range(clips[0].num_frames))
    s = ins.stats_videos(root, k=10, delta=30)
    assert s["clips"] == TINY.videos.clips and s["frames"] == sum(c.num_frames for c in clips)
    assert not s["missing_files"] and not s["unreadable_files"]


def test_robot_frames_are_the_robot_cameras_pictures_labelled_in_the_egohands_layout(tiny_data):
    """The extra labelled frames (the paper's 466): robot-camera frames of oracle + IK episodes whose seeds no
    evaluation uses, read by the EgoHands loader; each my_* box holds the drawn gripper (the robot's skin colour)."""
    from ego_lightning.classes import TASKS
    from ego_lightning.sim.episode import DEFAULT_FRAMES
    from ego_lightning.sim.robot_camera import ROBOT_SKIN

    root = tiny_data / "robot_frames"
    idx = eh.EgoHandsIndex(root)
    assert sorted(v.activity_id for v in idx.videos) == sorted(TASKS) * TINY.robot_frames.episodes
    assert all(int(v.video_id.rsplit("_", 1)[1]) < 1000 for v in idx.videos)  # never an evaluation episode
    s = ins.stats_egohands(root)
    n = TINY.robot_frames.episode_frames
    per_episode = {task: -(-(n or m) // TINY.robot_frames.every) for task, m in DEFAULT_FRAMES.items()}
    assert s["frames"] == sum(per_episode.values()) * TINY.robot_frames.episodes
    for v in idx.videos:
        for fr in v.frames:
            img = eh.read_rgb(eh.frame_path(root, v.video_id, fr.frame_num)).astype(float)
            names = [HAND_CLASSES[lab - 1] for lab in fr.labels]
            assert {"my_left", "my_right"} <= set(names), (v.video_id, fr.frame_num, names)
            for box, name in zip(fr.boxes, names):
                if not name.startswith("my_"):
                    continue
                x1, y1, x2, y2 = (int(round(c)) for c in box)
                inside = img[y1:y2, x1:x2].reshape(-1, 3)
                skin = np.linalg.norm(inside - np.array(ROBOT_SKIN), axis=1) < 60
                assert skin.mean() > 0.2, (v.video_id, fr.frame_num, name, skin.mean())  # the box holds a hand


def test_robot_logs_round_trip(tiny_data):
    root = tiny_data / "robot_logs"
    paths = rl.list_logs(root)
    assert len(paths) == TINY.robot_logs.logs
    cols = rl.read_log(paths[0])
    assert len(cols["t"]) == TINY.robot_logs.log_frames
    np.testing.assert_allclose(np.diff(cols["t"]), 1 / 30, atol=1e-5)
    s = ins.stats_robot_logs(root)
    assert (s["logs"] == TINY.robot_logs.logs
            and s["camera"] == {"width": TINY.image_size[0], "height": TINY.image_size[1]})
    dm = rl.RobotLogDataModule(root=str(root))
    dm.setup()
    assert len(dm.datasets["train"]) > 0
    meta = json.loads((root / "GENERATED.json").read_text())
    assert meta["version"] == synthetic.kind_version("robot_logs") and meta["kind"] == "robot_logs"
    assert meta["scale"] == {"name": "tiny", "image_size": list(TINY.image_size),
                             "robot_logs": {"logs": TINY.robot_logs.logs, "log_frames": TINY.robot_logs.log_frames}}


def test_same_seed_same_bytes_other_seed_differs(tmp_path):
    few = OmegaConf.merge(load_scale("tiny"), {"videos": {"clips": 4}})  # 4 clips of the tiny scale
    a = synthetic.generate("videos", few, 7, tmp_path / "a")
    b = synthetic.generate("videos", few, 7, tmp_path / "b")
    c = synthetic.generate("videos", few, 8, tmp_path / "c")
    assert tree_digest(a) == tree_digest(b) != tree_digest(c)
    e1 = synthetic.generate("robot_logs", "tiny", 7, tmp_path / "a")
    e2 = synthetic.generate("robot_logs", "tiny", 7, tmp_path / "b")
    assert tree_digest(e1) == tree_digest(e2)


def test_interrupted_generation_is_redone(tmp_path, monkeypatch):
    calls = []

    def broken(out, scale, seed, **kw):
        (out / "half_written.txt").write_text("x")
        calls.append(1)
        raise KeyboardInterrupt

    monkeypatch.setitem(synthetic.WRITERS, "robot_logs", broken)
    with pytest.raises(KeyboardInterrupt):
        synthetic.ensure_synthetic("robot_logs", "tiny", 0, tmp_path)
    key_dir = tmp_path / "synthetic" / synthetic.cache_key("tiny", 0, "robot_logs")
    assert not (key_dir / "robot_logs").exists()  # nothing that looks complete
    monkeypatch.undo()
    out, secs = synthetic.ensure_synthetic("robot_logs", "tiny", 0, tmp_path, return_seconds=True)
    assert (out / "GENERATED.json").is_file() and secs > 0
    out2, secs2 = synthetic.ensure_synthetic("robot_logs", "tiny", 0, tmp_path, return_seconds=True)
    assert out2 == out and secs2 == 0.0  # cached


def test_background_generation_writes_the_same_folder_and_then_finds_it(tmp_path):
    """The interaction clips drawn in a spawned process are the cached folder ensure_synthetic would write; a second
    background run (or the caller's own ensure_synthetic) finds them and generates nothing."""
    assert not synthetic.is_generated("videos", "tiny", 0, tmp_path)
    bg = synthetic.BackgroundGeneration("videos", "tiny", 0, tmp_path)
    secs = bg.join()
    assert bg.process.exitcode == 0 and secs > 0
    assert synthetic.is_generated("videos", "tiny", 0, tmp_path)
    out, again = synthetic.ensure_synthetic("videos", "tiny", 0, tmp_path, return_seconds=True)
    assert again == 0.0 and out == tmp_path / "synthetic" / synthetic.cache_key("tiny", 0, "videos") / "videos"
    assert synthetic.BackgroundGeneration("videos", "tiny", 0, tmp_path).join() == 0.0


def keys_of(scale, seed=0):
    return {kind: synthetic.cache_key(scale, seed, kind) for kind in synthetic.KINDS}


def test_cache_key_changes_with_the_scale_values_of_its_kind_and_seed():
    sc = OmegaConf.to_container(load_scale("tiny"))
    k0 = keys_of(sc)
    assert len(set(k0.values())) == len(synthetic.KINDS) == 4
    assert k0["videos"] == synthetic.cache_key("tiny", 0, "videos") != synthetic.cache_key("tiny", 1, "videos")
    more_clips = {**sc, "videos": {**sc["videos"], "clips": 13}}
    k1 = keys_of(more_clips)
    assert k1["videos"] != k0["videos"]
    assert k1["egohands"] == k0["egohands"] and k1["robot_logs"] == k0["robot_logs"]  # hand nets left alone
    k2 = keys_of({**sc, "egohands": {"frames_per_video": 9}})
    assert k2["egohands"] != k0["egohands"] and k2["videos"] == k0["videos"] and k2["robot_logs"] == k0["robot_logs"]
    # a stage's schedule is no data setting: it leaves every kind's data alone
    assert keys_of({**sc, "hand_net": {**sc["hand_net"], "epochs": 99}, "batch_size": 3}) == k0
    smaller = {**sc, "image_size": [64, 36]}
    assert all(synthetic.cache_key(smaller, 0, kind) != k0[kind] for kind in synthetic.KINDS)


def test_a_scale_without_the_kinds_subtree_is_a_clear_error():
    sc = OmegaConf.to_container(load_scale("tiny"))
    del sc["videos"]
    with pytest.raises(ValueError, match=r"lacks keys \['videos'\]"):
        synthetic.cache_key(sc, 0, "videos")
    assert synthetic.cache_key(sc, 0, "egohands") == synthetic.cache_key("tiny", 0, "egohands")


def test_each_kind_has_its_own_generator_version(monkeypatch):
    from ego_lightning import world
    from ego_lightning.sim import operator, robot_camera

    versions = {kind: synthetic.kind_version(kind) for kind in synthetic.KINDS}
    assert versions == {"egohands": f"{world.EGOHANDS_VERSION}-f1", "videos": f"{world.CLIPS_VERSION}-f2",
                        "robot_logs": f"operator-{operator.GENERATOR_VERSION}-f1",
                        "robot_frames": f"{robot_camera.ROBOT_CAMERA_VERSION}+{world.PARTNER_VERSION}-f1"}
    k0 = keys_of("tiny")
    assert all(versions[kind] in k0[kind] for kind in synthetic.KINDS)
    with monkeypatch.context() as m:  # a new clip generator: new interaction videos, the same EgoHands set
        m.setattr(world, "CLIPS_VERSION", "world-3")
        assert synthetic.kind_version("videos") == "world-3-f2"
        k1 = keys_of("tiny")
        assert (k1["videos"] != k0["videos"] and k1["egohands"] == k0["egohands"]
                and k1["robot_logs"] == k0["robot_logs"] and k1["robot_frames"] == k0["robot_frames"])
    with monkeypatch.context() as m:  # a new partner script: new robot frames (their partner) and the videos' key stays
        m.setattr(world, "PARTNER_VERSION", "world-3")
        k4 = keys_of("tiny")
        assert k4["robot_frames"] != k0["robot_frames"] and k4["videos"] == k0["videos"]
    with monkeypatch.context() as m:  # and vice versa
        m.setattr(world, "EGOHANDS_VERSION", "world-3")
        k2 = keys_of("tiny")
        assert (k2["egohands"] != k0["egohands"] and k2["videos"] == k0["videos"]
                and k2["robot_logs"] == k0["robot_logs"])
    with monkeypatch.context() as m:  # a kind's writer has its own format version too
        m.setitem(synthetic.FORMAT_VERSIONS, "robot_logs", "2")
        k3 = keys_of("tiny")
        assert k3["robot_logs"] != k0["robot_logs"] and {k3["egohands"], k3["videos"]} == {k0["egohands"], k0["videos"]}
    assert keys_of("tiny") == k0


def test_formats_generator_and_inspect_need_no_torch():
    """The readers and writers are plain I/O: the generator and ``stats``/``show`` run without torch or Lightning."""
    code = ("import sys\n"
            "import ego_lightning.data.formats.egohands, ego_lightning.data.formats.videos\n"
            "import ego_lightning.data.formats.robot_logs, ego_lightning.data.synthetic, ego_lightning.data.inspect\n"
            "print(sorted(m for m in ('torch', 'lightning', 'torchvision') if m in sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def test_the_datamodule_modules_re_export_the_format_names():
    from ego_lightning.data import egohands as deh
    from ego_lightning.data import videos as dvd
    from ego_lightning.data.formats import robot_logs as frl

    for mod, fmt in ((deh, eh), (dvd, vd), (rl, frl)):
        assert set(mod.__all__) <= set(dir(mod))
        shared = [n for n in mod.__all__ if hasattr(fmt, n)]
        assert shared and all(getattr(mod, n) is getattr(fmt, n) for n in shared)
    for dm in (deh.EgoHandsDataModule, dvd.InteractionVideoDataModule, rl.RobotLogDataModule):
        assert dm.__doc__ and dm.synthetic_kind in synthetic.KINDS


def cli(*args):
    return subprocess.run([sys.executable, "-m", "ego_lightning.data", *args], capture_output=True, text=True,
                          timeout=300)


def test_cli_stats_and_show(tiny_data, tmp_path):
    """The first command as a command line, the others the same ``__main__`` in this process (no imports to pay)."""
    for i, kind in enumerate(("egohands", "videos", "robot_logs")):
        run = cli if i == 0 else (lambda *a: run_main("data", list(a), expect_rc=None))
        r = run("stats", "--kind", kind, "--root", str(tiny_data / kind))
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["kind"] == kind
        sheet = tmp_path / f"{kind}.png"
        r = run("show", "--kind", kind, "--root", str(tiny_data / kind), "--out", str(sheet), "-n", "4")
        assert r.returncode == 0, r.stderr
        import cv2

        img = cv2.imread(str(sheet))
        assert img is not None and img.shape[0] > 50


def test_cli_bad_folder_is_a_clear_error(tmp_path):
    r = cli("stats", "--kind", "egohands", "--root", str(tmp_path))
    assert r.returncode == 2 and "metadata.mat" in r.stderr and "Traceback" not in r.stderr


def test_show_draws_the_paper_colours(tiny_data, tmp_path):
    from ego_lightning.classes import HAND_COLORS_RGB

    img = np.zeros((40, 60, 3), np.uint8)
    out = ins.draw_boxes(img, [{"hand": "my_right", "box": [5, 5, 30, 30]}], thickness=1)
    assert tuple(out[5, 10]) == HAND_COLORS_RGB["my_right"] == (0, 0, 255)


def test_videos_hold_the_objects_boxes_the_probe_reads(tiny_data, capsys):
    """``objects/<clip_id>.csv`` (SPEC §3) gives each table object's box per frame, as the world draws it; the
    probe's in-memory labels (:func:`ego_lightning.data.probe.world_labels`) are the same rows. (The session's
    ``tiny_data``: ``generate("all", "tiny", 3)`` writes the same ``videos`` folder as ``generate("videos", ...)``.)"""
    from ego_lightning.data.probe import labels_from_rows, world_labels
    from ego_lightning.world import make_interaction_clip

    root = tiny_data / "videos"
    sc = synthetic._scale_dict("tiny", "videos")
    clip_id, task, n, clip_seed = synthetic.clip_specs(sc, 3)[1]
    objects = vd.read_objects(root / "objects" / f"{clip_id}.csv")
    assert sorted(objects) == list(range(n))
    ann = make_interaction_clip(clip_seed, task, n, tuple(sc["image_size"])).annotation(n - 1)
    kinds = {o["object_id"]: o["kind"] for o in objects[n - 1]}
    assert kinds == {i: o["kind"] for i, o in enumerate(ann.context["objects"]) if o["box"] is not None}
    for o in objects[n - 1]:  # each box holds the object's centre and lies in the image
        x1, y1, x2, y2 = o["box"]
        cx, cy = ann.context["objects"][o["object_id"]]["x"], ann.context["objects"][o["object_id"]]["y"]
        assert 0 <= x1 < x2 <= sc["image_size"][0] and 0 <= y1 < y2 <= sc["image_size"][1]
        assert x1 - 1 <= cx <= x2 + 1 and y1 - 1 <= cy <= y2 + 1
    from_files = labels_from_rows(clip_id, task, n, vd.read_boxes(root / "boxes" / f"{clip_id}.csv"), objects,
                                  tuple(sc["image_size"]))
    in_memory = world_labels(sc, 3, clips=2)[1]
    np.testing.assert_allclose(from_files.hands, in_memory.hands, atol=0.2)  # the CSV keeps 2 decimals
    assert from_files.objects[n - 1].keys() == in_memory.objects[n - 1].keys()
    # The probe CLI reads such a folder as a user's own would be read.
    from ego_lightning.data.probe import main

    assert main(["--root", str(root), "--scale", "tiny", "--history", "1", "3", "--probes", "ridge"]) == 0
    out = capsys.readouterr().out
    assert "7 training / 5 held-out clips" in out and "ridge  objects" in out


def test_a_bad_objects_csv_names_the_file_and_the_field(tmp_path):
    path = tmp_path / "objects" / "a.csv"
    path.parent.mkdir()
    path.write_text("frame,object_id,kind,x1,y1,x2\n")
    with pytest.raises(DataFormatError, match=r"a.csv \[y2\]: missing columns"):
        vd.read_objects(path)
    path.write_text("frame,object_id,kind,x1,y1,x2,y2\n0,1,cup,1,2,nan,4\n")
    with pytest.raises(DataFormatError, match=r"a.csv \[row 2\]: NaN"):
        vd.read_objects(path)
    path.write_text("frame,object_id,kind,x1,y1,x2,y2\n0,one,cup,1,2,3,4\n")
    with pytest.raises(DataFormatError, match=r"row 2"):
        vd.read_objects(path)


def test_the_feature_probe_reads_the_history_in_the_maps_and_names_a_mismatch(tmp_path, capsys):
    """``probe --features DIR`` reads a feature cache as r sees it, aligned with the boxes: in maps whose level
    climbs at my right hand's speed (each clip its own speed, and the level its own offset), the changes of K=10
    tell where the hand will be and F_t alone does not."""
    import json

    from ego_lightning.data.features import META_NAME
    from ego_lightning.data.probe import main

    rng = np.random.default_rng(0)
    size, (c, h, w), n = (160, 90), (2, 9, 16), 80
    root, cache = tmp_path / "videos", tmp_path / "features"
    (root / "boxes").mkdir(parents=True)
    cache.mkdir()
    infos = []
    for i in range(30):
        clip_id, speed, x0 = f"c{i:02d}", rng.uniform(-0.6, 0.6), rng.uniform(20, 140)
        xs = x0 + speed * np.arange(n)
        vd.write_boxes(root / "boxes" / f"{clip_id}.csv", {
            t: [{"hand": "my_right", "box": [x - 8, 60.0, x + 8, 80.0]}] for t, x in enumerate(xs)})
        level = rng.uniform(-3, 3) + speed * np.arange(n) / 4.0  # [T]
        f = np.concatenate([np.broadcast_to(level[:, None, None, None], (n, 1, h, w)),
                            rng.normal(size=(n, c - 1, h, w))], 1)
        np.save(cache / f"{clip_id}.npy", f.astype(np.float16))
        infos.append(vd.ClipInfo(clip_id, "push_trivet", 30, n))
    vd.write_index(root, infos)
    meta = {"format": "2", "key": "test", "data_root": str(root), "feature_shape": [c, h, w],
            "clips": {i.clip_id: n for i in infos}}
    (cache / META_NAME).write_text(json.dumps(meta))
    args = ["--features", str(cache), "--image-size", *map(str, size), "--history", "1", "10", "--probes", "ridge"]
    assert main([*args, "--json", str(tmp_path / "p.json")]) == 0
    assert "from the feature maps of" in capsys.readouterr().out
    k1, k10 = (r["ridge"]["map"]["all"] for r in json.loads((tmp_path / "p.json").read_text())["results"])
    assert k10 < 0.5 * k1, (k1, k10)
    meta["clips"]["c00"] = n - 1  # a cache of other clips than the boxes: a clear error, not silent misalignment
    (cache / META_NAME).write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="c00"):
        main(args)
