"""Streaming prediction (``python -m ego_lightning.predict``), the ONNX export and its torch-free runtime, and
``data index``: on the tiny pipeline's trained K=10 regressor and frames of the synthetic world."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import cv2
import numpy as np
import pytest
import torch
from _pipeline import ROOT, run_cli


@pytest.fixture(scope="module")
def predictor(tiny_pipeline):
    from ego_lightning import checkpoints

    return checkpoints.regressor_from(checkpoints.read(tiny_pipeline.regressor_ckpt, expect_stage="regressor")).eval()


@pytest.fixture(scope="module")
def frames(predictor):
    """24 frames of a seeded push clip at the network's size, the partner coming and my right hand reaching."""
    from ego_lightning.export import parity_frames

    return parity_frames(predictor.image_size, 24, seed=5)


def _write_mp4(path, frames, fps=30):
    h, w = frames.shape[1:3]
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
    for f in frames:
        wr.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    wr.release()
    return path


def _decoded(path):
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        out.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    cap.release()
    return np.stack(out)


def test_streaming_equals_the_full_window_prediction(predictor, frames):
    """step() keeps K maps in ring-buffer order: at every t it gives what predict_frames gives on frames t-K+1..t,
    and nothing during the warm-up."""
    k = predictor.k
    predictor.reset()
    for t, f in enumerate(frames):
        got = predictor.step(f)
        if t < k - 1:
            assert got is None and predictor.warming_up
            continue
        want = predictor.predict_frames(torch.from_numpy(frames[t - k + 1:t + 1]).permute(0, 3, 1, 2))[0]
        _assert_same_detections(got, want)


def _assert_same_detections(got, want, box_atol=1e-3, score_atol=1e-5):
    """The same detections up to the order of equal scores: g on one frame and on K frames at once differs in the
    last float bits, which can swap two boxes of one score in h's sorted output. Each detection must have its own
    partner in the other list, of the same class and score, the box within ``box_atol`` pixels."""
    from scipy.optimize import linear_sum_assignment

    assert len(got["boxes"]) == len(want["boxes"])
    assert torch.allclose(got["scores"], want["scores"], atol=score_atol)  # both sorted by score
    cost = torch.cdist(got["boxes"].double(), want["boxes"].double(), p=float("inf"))
    cost[(got["labels"][:, None] != want["labels"][None]) |
         ((got["scores"][:, None] - want["scores"][None]).abs() > score_atol)] = 1e9
    rows, cols = linear_sum_assignment(cost.numpy())
    assert float(cost[rows, cols].max()) <= box_atol, "a detection has no partner of its class, score and box"


def test_folding_batch_norm_keeps_the_streamed_boxes(predictor, frames):
    """predict's torch backend folds g's and h's BatchNorms into their convs: no BatchNorm is left in the
    network, and the streamed top boxes are the unfolded predictor's (a network in training mode is refused)."""
    import copy

    from ego_lightning.models.hand_net import fold_batch_norm

    folded = copy.deepcopy(predictor).eval().fold_batch_norm()
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.hand_net.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in predictor.hand_net.modules())
    predictor.reset()
    folded.reset()
    for f in frames:
        want, got = predictor.step_top(f), folded.step_top(f)
        assert (want is None) == (got is None)
        if want is not None:
            assert want.keys() == got.keys()
            for c in want:
                np.testing.assert_allclose(got[c][0], want[c][0], atol=1e-3)
                assert abs(got[c][1] - want[c][1]) < 1e-5
    with pytest.raises(RuntimeError, match="training mode"):
        fold_batch_norm(copy.deepcopy(predictor.hand_net).train())


def test_predict_writes_a_line_and_a_frame_per_input_frame_in_the_inputs_pixels(predictor, frames, tiny_pipeline,
                                                                                tmp_path):
    """A video twice the network's size: the mp4 has every frame, the JSONL one line per frame (K-1 warming up),
    and the boxes are the predictor's on the resized frames, mapped to the input's pixels."""
    from ego_lightning.evaluation.metrics import one_box_per_class

    w, h = predictor.image_size
    big = np.stack([cv2.resize(f, (2 * w, 2 * h), interpolation=cv2.INTER_LINEAR) for f in frames])
    video = _write_mp4(tmp_path / "in.mp4", big)
    out = tmp_path / "out"
    r = run_cli("predict", [f"input={video}", f"ckpt_path={tiny_pipeline.run}", f"output={out}", "show_current=true",
                            "progress=false", f"hydra.run.dir={tmp_path / 'run'}"], tiny_pipeline.root)
    assert "frames/s" in r.stdout and "p95" in r.stdout
    lines = [json.loads(x) for x in (out / "predictions.jsonl").read_text().splitlines()]
    decoded_in = _decoded(video)
    assert len(lines) == len(decoded_in) == len(frames)
    assert len(_decoded(out / "predictions.mp4")) == len(frames)
    k = predictor.k
    assert all(x.get("warming_up") for x in lines[:k - 1]) and not any(x.get("warming_up") for x in lines[k - 1:])
    assert all(x["image_size"] == [2 * w, 2 * h] and "current" in x for x in lines)
    predictor.reset()
    thr = predictor.score_threshold
    n_boxes = 0
    for t, (line, f) in enumerate(zip(lines, decoded_in)):
        det = predictor.step(cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA))
        if det is None:
            continue
        assert line["frame"] == t and line["target_frame"] == t + predictor.delta
        want = one_box_per_class(det["boxes"] * 2, det["scores"], det["labels"], thr)
        assert [b["hand"] for b in line["method"]] == [b["hand"] for b in want]
        for a, b in zip(line["method"], want):
            assert np.allclose(a["box"], b["box"], atol=1e-2)
            n_boxes += 1
    assert n_boxes > 0, "no future box at all: the test would check nothing"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == len(frames) and summary["warming_up_frames"] == k - 1
    assert summary["latency_ms"]["p50"] > 0


def test_a_stream_shorter_than_k_and_bad_inputs(predictor, frames, tiny_pipeline, tmp_path):
    """Fewer than K frames: every frame written, warming up, exit 0. A folder whose images differ in size, a file
    that is not a video, a missing input, an empty or a truncated video, a checkpoint of another stage: a clear
    error naming the file (exit 2 from the command line, no traceback)."""
    from ego_lightning.data.errors import DataFormatError
    from ego_lightning.data.stream import open_stream
    from ego_lightning.predict import OnnxBackend, TorchBackend, run_stream
    from ego_lightning.utils.errors import UserError

    folder = tmp_path / "few"
    folder.mkdir()
    for i, f in enumerate(frames[:3]):
        cv2.imwrite(str(folder / f"{i:04d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    out = tmp_path / "few_out"
    summary = run_stream(TorchBackend(predictor), open_stream(folder), out, quiet=True)
    assert summary["frames"] == 3 and summary["predicted_frames"] == 0
    lines = [json.loads(x) for x in (out / "predictions.jsonl").read_text().splitlines()]
    assert [x["frame"] for x in lines] == [0, 1, 2] and all(x["warming_up"] for x in lines)
    assert len(_decoded(out / "predictions.mp4")) == 3

    odd = tmp_path / "odd"
    odd.mkdir()
    cv2.imwrite(str(odd / "0000.png"), frames[0])
    cv2.imwrite(str(odd / "0001.png"), cv2.resize(frames[1], (50, 40)))
    not_video = tmp_path / "notes.mp4"
    not_video.write_text("not a video")
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    for bad, says in [(odd, "0001.png"), (not_video, "notes.mp4"), (tmp_path / "nothing.mp4", "does not exist"),
                      (empty, "empty.mp4")]:
        with pytest.raises(DataFormatError, match=says):
            for _ in open_stream(bad):
                pass
    # a truncated video: what decodes is written, then the error says how many frames of how many
    avi = tmp_path / "cut.avi"
    wr = cv2.VideoWriter(str(avi), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, tuple(predictor.image_size))
    for f in frames:
        wr.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    wr.release()
    data = avi.read_bytes()
    avi.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.raises(UserError, match=rf"cut.avi: decodes to \d+ frames but its header says {len(frames)}"):
        run_stream(TorchBackend(predictor), open_stream(avi), tmp_path / "cut_out", video=False, quiet=True)
    n_cut = len((tmp_path / "cut_out" / "predictions.jsonl").read_text().splitlines())
    assert 0 < n_cut < len(frames)
    with pytest.raises(UserError, match="stage 'hand_net'.*regressor"):
        TorchBackend.from_path(tiny_pipeline.hand_net_ckpt)
    with pytest.raises(UserError, match="ego_lightning.export"):
        OnnxBackend(tiny_pipeline.regressor_ckpt)
    r = run_cli("predict", [f"input={not_video}", f"output={tmp_path / 'bad_out'}",
                            f"ckpt_path={tiny_pipeline.regressor_ckpt}", f"hydra.run.dir={tmp_path / 'run'}"],
                tiny_pipeline.root, expect_rc=2)
    assert "notes.mp4" in r.stderr and "Traceback" not in r.stderr, r.stderr[-1500:]


def test_a_live_stream_drops_and_counts_the_frames_that_arrive_while_busy(frames, tmp_path):
    """A file read as a camera (paced at its fps, the newest frame kept): a slow consumer gets fewer frames, in
    order, and every source frame is either delivered or counted as dropped."""
    import time

    from ego_lightning.data.stream import open_stream

    video = _write_mp4(tmp_path / "cam.mp4", frames, fps=60)
    stream = open_stream(video, live=True)
    got = []
    for fr in stream:
        got.append((fr.index, fr.dropped_before))
        time.sleep(0.05)  # a pipeline three times slower than the camera
    stream.close()
    idx = [i for i, _ in got]
    assert idx == sorted(idx) and idx[-1] == len(frames) - 1
    assert stream.dropped > 0 and stream.delivered + stream.dropped == len(frames)
    assert sum(d for _, d in got) == stream.dropped


@pytest.fixture(scope="module")
def exported(predictor, tmp_path_factory):
    from ego_lightning.export import export_onnx

    out = tmp_path_factory.mktemp("export") / "onnx"
    man = export_onnx(predictor, out, parity={"frames": predictor.k + 8, "seed": 5})
    return out, man


def test_the_export_matches_eager_pytorch(exported, predictor):
    out, man = exported
    p = man["parity"]
    assert max(p["max_abs_diff"].values()) <= 1e-4 and p["windows_compared"] > 0 and not p["windows_mismatched"]
    assert json.loads((out / "perception.json").read_text())["k"] == predictor.k
    assert {f.name for f in out.iterdir()} == {"g.onnx", "rh.onnx", "h.onnx", "anchors.npy", "perception.json"}


def test_the_exported_perception_runs_without_torch(exported, predictor, frames, tmp_path):
    """ONNX Runtime + numpy, with every torch import blocked, streams the frames to the same final boxes as the
    eager predictor (where no two scores tie)."""
    from ego_lightning.export import untied_prefix

    out, _ = exported
    np.save(tmp_path / "frames.npy", frames)
    script = textwrap.dedent(f"""
        import importlib.abc, json, sys
        import numpy as np

        class NoTorch(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("torch", "torchvision", "lightning", "pytorch_lightning"):
                    raise ImportError("torch is blocked in this test: " + name)

        sys.meta_path.insert(0, NoTorch())
        from ego_lightning.deploy.runtime import OnnxFutureHandPredictor

        p = OnnxFutureHandPredictor({str(out)!r}, threads=1)
        res = []
        for f in np.load({str(tmp_path / 'frames.npy')!r}):
            d = p.step(f)
            res.append(None if d is None else {{k: v.tolist() for k, v in d.items()}})
        assert "torch" not in sys.modules
        json.dump(res, open({str(tmp_path / 'onnx.json')!r}, "w"))
    """)
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    got = json.loads((tmp_path / "onnx.json").read_text())
    predictor.reset()
    compared = 0
    for f, g in zip(frames, got):
        want = predictor.step(f)
        assert (want is None) == (g is None)
        if want is None:
            continue
        want = {k: v.numpy() for k, v in want.items()}
        n = min(untied_prefix(want["scores"]), untied_prefix(g["scores"]))
        assert g["labels"][:n] == want["labels"][:n].tolist()
        assert np.allclose(np.asarray(g["boxes"])[:n], want["boxes"][:n], atol=1e-3)
        assert np.allclose(g["scores"][:n], want["scores"][:n], atol=1e-4)
        compared += n
    assert compared > 0


def test_predict_with_the_onnx_backend_gives_the_eager_boxes(exported, predictor, frames, tmp_path):
    from ego_lightning.data.stream import open_stream
    from ego_lightning.predict import OnnxBackend, TorchBackend, run_stream

    out, _ = exported
    video = _write_mp4(tmp_path / "in.mp4", frames)
    res = {}
    for be in (TorchBackend(predictor), OnnxBackend(out, threads=1)):
        predictor.reset()
        run_stream(be, open_stream(video), tmp_path / be.name, video=False, quiet=True)
        res[be.name] = [json.loads(x) for x in (tmp_path / be.name / "predictions.jsonl").read_text().splitlines()]
        assert not (tmp_path / be.name / "predictions.mp4").exists()
    n = 0
    for a, b in zip(res["torch"], res["onnx"]):
        assert [x["hand"] for x in a.get("method", [])] == [x["hand"] for x in b.get("method", [])]
        for x, y in zip(a.get("method", []), b.get("method", [])):
            assert np.allclose(x["box"], y["box"], atol=1e-2)
            n += 1
    assert n > 0


def test_data_index_writes_the_index_the_loader_reads(frames, tmp_path):
    from ego_lightning.data.formats.videos import read_index

    clips = tmp_path / "mine" / "clips"
    clips.mkdir(parents=True)
    _write_mp4(clips / "kitchen_push_trivet_01.mp4", frames[:20], fps=25)
    _write_mp4(clips / "kitchen_clear_table_02.mp4", frames[:13])
    (clips / "desk_clear_table_03").mkdir()
    for i, f in enumerate(frames[:7]):
        cv2.imwrite(str(clips / "desk_clear_table_03" / f"frame_{i:06d}.jpg"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    r = subprocess.run([sys.executable, "-m", "ego_lightning.data", "index", "--root", str(tmp_path / "mine"),
                        "--task-from", r"_(clear_table|push_trivet)_"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    got = {c.clip_id: (c.task, c.fps, c.num_frames) for c in read_index(tmp_path / "mine")}
    assert got == {"kitchen_push_trivet_01": ("push_trivet", 25.0, 20),
                   "kitchen_clear_table_02": ("clear_table", 30.0, 13), "desk_clear_table_03": ("clear_table", 30.0, 7)}
    (clips / "broken_push_trivet_04.mp4").write_bytes(b"\x00" * 64)
    r = subprocess.run([sys.executable, "-m", "ego_lightning.data", "index", "--root", str(tmp_path / "mine")],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "broken_push_trivet_04.mp4" in r.stderr
