"""One benchmark report: ``make bench`` (``python benchmarks/report.py``) writes ``outputs/bench/bench.json`` and
``bench.md`` and prints the tables.

Every network is built from the presets' configs (``conf/``: ``model/backbone``, ``model/autoencoder``,
``model/regressor`` of the preset, the scale's image size), with untrained weights unless ``--ckpt`` names a
regressor checkpoint (then a row for it is added): speed does not depend on the weights, except h's
post-processing, which with random weights sees many boxes above its 0.01 score floor (an upper bound).

Sections (each figure records how it was measured):
- ``machine``: CPU model, cores, torch / onnxruntime versions, the thread count used;
- ``sgemm``: float32 2048² matmul GFLOP/s, in this process, at the same threads (``torch.matmul``, i.e. MKL), and
  the same 2048³ GEMM run by oneDNN, the library torch's CPU convolutions use, as a 1×1 convolution
  (``onednn_gflops``): on a CPU where MKL does not take its fastest path (AMD's, whose AVX-512 it does not use),
  convolutions beat the first, so each share is given against both;
- ``networks``: batch-1 latency and FLOPs (``torch.utils.flop_counter.FlopCounterMode``) of g, r and h's head,
  achieved GFLOP/s and its share of both GEMM rates; h's post-processing (decode, NMS) and the top-box path;
- ``streaming``: ``ego_lightning.predict``'s loop on an mp4 of the synthetic world (decode, resize, g, r, h,
  drawing and writing), per-frame latency p50/p95 and frames/s, ``cpu`` preset at K = 1, 5, 10 with eager
  PyTorch and ONNX Runtime (the same threads), the ``paper`` preset at K = 10 (eager);
- ``ring_buffer``: one g pass per frame against recomputing the K encodings, at K = 10; ``k_latency``: the
  networks' step of K = 1, 5, 10 timed in turn on the same frames, each K against K = 1;
- ``training``: samples/s of each stage's optimisation step (hand network, r at each K, the manipulation MLP);
- ``world``: generator frames/s at the scale's size; ``simulator``: physics steps/s alone and closed-loop
  control steps/s (robot-camera rendering, the cpu perception at K = 10 every step, m).

    python benchmarks/report.py [--scale default|tiny] [--threads 2] [--reps 20] [--frames 90] [--out DIR]
"""

from __future__ import annotations

import argparse
import copy
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench_hand_net


def median_ms(fn, reps: int, warmup: int = 2) -> float:
    """The median wall time of ``fn()`` in ms over ``reps`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1000.0 * statistics.median(ts)


def machine(threads: int) -> dict:
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import onnxruntime

        ort_version = onnxruntime.__version__
    except ImportError:
        ort_version = None
    return {"cpu": cpu, "cores": os.cpu_count(), "torch": torch.__version__, "onnxruntime": ort_version,
            "python": platform.python_version(), "threads": threads}


@torch.no_grad()
def sgemm(reps: int, n: int = 2048) -> dict:
    a, b = torch.rand(n, n), torch.rand(n, n)
    ms = median_ms(lambda: a @ b, reps, warmup=3)
    # the same GEMM through oneDNN: a 1x1 convolution of n channels to n over n pixels is [n, n] @ [n, n]
    x, w = torch.rand(1, n, n, 1), torch.rand(n, n, 1, 1)
    ms_dnn = median_ms(lambda: torch.nn.functional.conv2d(x, w), reps, warmup=3)
    return {"n": n, "ms": ms, "gflops": 2 * n ** 3 / (ms / 1000) / 1e9,
            "onednn_ms": ms_dnn, "onednn_gflops": 2 * n ** 3 / (ms_dnn / 1000) / 1e9,
            "how": f"float32 {n}x{n} @ {n}x{n}, median of {reps} after 3 warm-ups: torch.matmul (MKL), and "
                   f"oneDNN as a 1x1 convolution of {n} channels over {n} pixels"}


def build_predictor(preset: str, scale: str, k: int, image_size=None):
    """A FutureHandPredictor from the presets' configs (untrained)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from ego_lightning.config import CONF_DIR
    from ego_lightning.models.future import FutureHandPredictor
    from ego_lightning.models.hand_net import HandNet
    from ego_lightning.models.regressor import build_regressor

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        hcfg = compose("train", overrides=["+experiment=hand_net", f"scale={scale}", f"model/backbone={preset}",
                                           f"model/autoencoder={preset}"])
        rcfg = compose("train", overrides=[f"+experiment=k{k}", f"scale={scale}", f"model/regressor={preset}"])
    hm = OmegaConf.to_container(hcfg.model, resolve=True)
    size = tuple(image_size or hm["image_size"])
    torch.manual_seed(0)
    net = HandNet.from_config(hm["backbone"], hm["autoencoder"], hm["detector"], size).eval()
    reg = build_regressor(net.feature_shape()[0], k, OmegaConf.to_container(rcfg.model.regressor, resolve=True))
    return FutureHandPredictor(net, reg, k, delta=30, score_threshold=0.5).eval(), hcfg, rcfg


@torch.inference_mode()
def k_latency(preds: dict, reps: int) -> dict:
    """The networks' step (g on the newest frame into the ring buffer, r, h's top box per class; BatchNorm folded,
    as ``predict`` runs them) of each K's predictor, called in turn on the same frames, so a slow spell of the
    machine falls on every K alike: medians and each K's ratio to K=1 (the streaming rows run one K after another
    and move by ±30 % between runs on a shared VM)."""
    folded = {k: copy.deepcopy(p).fold_batch_norm().eval() for k, p in preds.items()}
    w, h = next(iter(folded.values())).image_size
    frames = [(np.random.default_rng(i).random((h, w, 3)) * 255).astype(np.uint8) for i in range(8)]
    for p in folded.values():
        p.reset()
        for f in frames + frames:  # past the warm-up of the largest K
            p.step_top(f)
    ms: dict = {k: [] for k in folded}
    for i in range(reps):
        for k, p in folded.items():
            t = time.perf_counter()
            p.step_top(frames[i % len(frames)])
            ms[k].append(1000.0 * (time.perf_counter() - t))
    med = {k: statistics.median(v) for k, v in ms.items()}
    base = med[min(med)]
    return {"p50_ms": {f"K={k}": v for k, v in med.items()},
            "ratio_to_k1": {f"K={k}": v / base for k, v in med.items()},
            "how": f"eager, {torch.get_num_threads()} threads, batch 1, each K's step_top in turn on the same frames, "
                   f"median of {reps} after the warm-up"}


def _flops(fn) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as fc:
        fn()
    return int(fc.get_total_flops())


@torch.no_grad()
def matmul_ceiling(fn, module: torch.nn.Module, reps: int, gemm: dict, warmup: int = 2) -> dict:
    """``fn``'s convolutions (those of ``module``) as one plain matmul each, timed at the same threads: a conv
    computed as a GEMM over its unfolded input cannot beat its GEMM, so this is the rate those layer shapes allow
    (the unfolding itself not counted). Conv2d: ``[N·H_out·W_out, C_in/groups·k²] @ [·, C_out]``; ConvTranspose2d:
    ``[N·H_in·W_in, C_in] @ [C_in, C_out·k²]`` (the col2im form)."""
    shapes: list[tuple[int, int, int]] = []

    def hook(m, inputs, out):
        kh, kw = m.kernel_size
        if isinstance(m, torch.nn.ConvTranspose2d):
            x = inputs[0]
            shapes.append((x.shape[0] * x.shape[2] * x.shape[3], m.in_channels, m.out_channels * kh * kw))
        else:
            shapes.append((out.shape[0] * out.shape[2] * out.shape[3], m.in_channels // m.groups * kh * kw,
                           m.out_channels))

    convs = [m for m in module.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d))]
    handles = [m.register_forward_hook(hook) for m in convs]
    try:
        fn()
    finally:
        for h in handles:
            h.remove()
    mats = [(torch.rand(m, k), torch.rand(k, n)) for m, k, n in shapes]
    ms = median_ms(lambda: [a @ b for a, b in mats], reps, warmup)
    flop = sum(2 * m * k * n for m, k, n in shapes)
    return {"ms": ms, "gflop": flop / 1e9, "gflops": flop / 1e9 / (ms / 1000), "layers": len(shapes),
            "share_of_sgemm": flop / 1e9 / (ms / 1000) / gemm["gflops"],
            "how": "each conv of the part as one torch.matmul of its im2col shape (random operands), the same "
                   "threads, median of the whole sequence"}


@torch.no_grad()
def networks(pred, reps: int, gemm: dict, warmup: int = 2) -> dict:
    w, h = pred.image_size
    x = torch.rand(1, 3, h, w)
    f = pred.features(x)
    window = f.unsqueeze(1).expand(1, pred.k, *f.shape[1:]).contiguous()
    fhat = pred.regress(window)
    net = pred.hand_net
    folded = copy.deepcopy(pred).fold_batch_norm()  # what predict runs (TorchBackend.from_path)
    parts = {"g": lambda: pred.features(x), "r": lambda: pred.regress(window),
             "h_head": lambda: net.head_outputs(fhat), "g_folded": lambda: folded.features(x),
             "h_head_folded": lambda: folded.hand_net.head_outputs(fhat)}
    out = {}
    for name, fn in parts.items():
        ms = median_ms(fn, reps, warmup)
        fl = _flops(fn)
        out[name] = {"ms": ms, "gflop": fl / 1e9, "gflops": fl / 1e9 / (ms / 1000),
                     "share_of_sgemm": fl / 1e9 / (ms / 1000) / gemm["gflops"],
                     "share_of_onednn_gemm": fl / 1e9 / (ms / 1000) / gemm["onednn_gflops"],
                     "matmul_ceiling": matmul_ceiling(fn, {"r": pred.regressor, "g_folded": folded.hand_net,
                                                           "h_head_folded": folded.hand_net}.get(name, net), reps,
                                                      gemm, warmup)}
    full = median_ms(lambda: net.h(fhat), reps, warmup)
    top = median_ms(lambda: net.top_per_class(fhat), reps, warmup)
    out["h_postprocess"] = {"ms": max(0.0, full - out["h_head"]["ms"]), "h_ms": full,
                            "how": "h (head + decode + NMS of torchvision's SSD) minus the head alone"}
    out["h_top_per_class"] = {"ms": max(0.0, top - out["h_head"]["ms"]), "top_ms": top,
                              "how": "the robot's path: one argmax and 4 decodes, minus the head alone"}
    out["how"] = f"batch 1, {torch.get_num_threads()} threads, median of {reps} after {warmup} warm-ups, no_grad"
    return out


def onnx_networks(folder: Path, eager: dict, reps: int, threads: int, pred=None) -> dict:
    """ONNX Runtime's g, r+h and h's head (and h's top boxes in numpy) on the export of the same networks, with the
    FLOPs counted on the eager ones; with ``pred`` (the exported predictor) also r alone, exported here the way the
    export writes its graphs (the deployed chain runs r and h as one graph, ``rh.onnx``)."""
    from ego_lightning.deploy.runtime import OnnxFutureHandPredictor, session
    from ego_lightning.export import _export

    p = OnnxFutureHandPredictor(folder, threads=threads)
    w, h = p.image_size
    frame = (np.random.default_rng(0).random((h, w, 3)) * 255).astype(np.uint8)
    f = p.features(frame)
    window = np.ascontiguousarray(np.repeat(f[:, None], p.k, axis=1))
    head = p.head_of_window(window)
    parts = [("g", lambda: p.features(frame), eager["g"]["gflop"]),
             ("rh", lambda: p.head_of_window(window), eager["r"]["gflop"] + eager["h_head"]["gflop"]),
             ("h_head", lambda: p.head_of_features(f), eager["h_head"]["gflop"])]
    if pred is not None:
        flat = torch.from_numpy(window).flatten(1, 2)
        _export(pred.regressor.eval(), flat, folder / "r_alone.onnx", "window", ["features"], 17)
        r_sess, r_in = session(folder / "r_alone.onnx", threads), {"window": flat.numpy()}
        parts.insert(1, ("r", lambda: r_sess.run(None, r_in), eager["r"]["gflop"]))
    out = {}
    for name, fn, gflop in parts:
        ms = median_ms(fn, reps)
        out[name] = {"ms": ms, "gflop": gflop, "gflops": gflop / (ms / 1000)}
    out["top_per_class"] = {"ms": median_ms(lambda: p.top(head), reps), "how": "numpy: softmax, argmax, 4 decodes"}
    out["how"] = f"ONNX Runtime CPU, {threads} intra-op threads, batch 1, median of {reps} after 2 warm-ups"
    return out


def _clip_video(path: Path, size, frames: int) -> Path:
    import cv2

    from ego_lightning.world import make_interaction_clip

    clip = make_interaction_clip(0, "push_trivet", max(frames, 30), tuple(size), arrives=True)
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, tuple(size))
    for t in range(frames):
        wr.write(cv2.cvtColor(clip.frame(t).image, cv2.COLOR_RGB2BGR))
    wr.release()
    return path


def streaming(pred, video: Path, tmp: Path, backend: str, threads: int) -> dict:
    from ego_lightning.data.stream import open_stream
    from ego_lightning.predict import OnnxBackend, TorchBackend, run_stream

    if backend == "torch":  # as predict runs a checkpoint: BatchNorm folded into the convs
        be = TorchBackend(copy.deepcopy(pred).fold_batch_norm(), "presets")
    else:
        from ego_lightning.export import export_onnx

        folder = tmp / f"onnx_k{pred.k}"
        export_onnx(pred, folder, parity={"frames": pred.k + 3})
        be = OnnxBackend(folder, threads=threads)
    pred.reset()
    s = run_stream(be, open_stream(video), tmp / f"stream_{backend}_{pred.k}", quiet=True)
    # the networks alone: the same frames, decoded beforehand, through the backend's step (g, r, h's top boxes)
    frames = [f.image for f in open_stream(video)]
    be.predictor.reset()
    for f in frames[:pred.k - 1]:
        be.step(f)
    alone = []
    for f in frames[pred.k - 1:]:
        t = time.perf_counter()
        be.step(f)
        alone.append(1000.0 * (time.perf_counter() - t))
    return {"backend": backend, "k": pred.k, "frames": s["frames"], "p50_ms": s["latency_ms"]["p50"],
            "p95_ms": s["latency_ms"]["p95"], "fps_at_p50": 1000.0 / s["latency_ms"]["p50"],
            "networks_p50_ms": float(np.percentile(alone, 50)), "networks_p95_ms": float(np.percentile(alone, 95)),
            "networks_fps_at_p50": 1000.0 / float(np.percentile(alone, 50)),
            "wall_frames_per_s": s["frames_per_s"], "threads": threads,
            "how": "ego_lightning.predict.run_stream on an mp4 of the synthetic world: per predicted frame, "
                   "decode + resize + g + r + h + drawing + mp4/JSONL writing; wall frames/s includes the warm-up; "
                   "networks_*: the backend's step alone (g on the newest frame, r, h's top box per class) on the "
                   "same frames, decoded beforehand"}


@torch.no_grad()
def ring_buffer(pred, reps: int) -> dict:
    w, h = pred.image_size
    frames = torch.rand(pred.k, 3, h, w)
    ring = pred.features(frames).unsqueeze(0)

    def online():
        newest = pred.features(frames[-1:])
        pred.future_reader.h(pred.regress(torch.cat([ring[:, 1:], newest.unsqueeze(1)], 1)))

    def recompute():
        pred.future_reader.h(pred.regress(pred.features(frames).unsqueeze(0)))

    a, b = median_ms(online, reps), median_ms(recompute, reps)
    return {"k": pred.k, "ring_buffer_ms": a, "recompute_ms": b, "speedup": b / a,
            "how": f"batch 1, median of {reps}: g on the newest frame + r + h, against g on all K frames + r + h"}


def training(scale: str, reps: int) -> dict:
    from bench_hand_net import joint_step
    from omegaconf import OmegaConf

    from ego_lightning.models.hand_net import HandNet
    from ego_lightning.models.manipulation import ManipulationPolicy
    from ego_lightning.models.regressor import squared_l2

    out = {}
    pred, hcfg, rcfg = build_predictor("cpu", scale, 10)
    hm = OmegaConf.to_container(hcfg.model, resolve=True)
    net = HandNet.from_config(hm["backbone"], hm["autoencoder"], hm["detector"], hm["image_size"]).train()
    batch = int(hcfg.scale.batch_size)
    ms = median_ms(joint_step(net, batch), max(3, reps // 4), warmup=1)
    out["hand_net"] = {"samples_per_s": batch / (ms / 1000), "batch": batch,
                       "how": "multibox + reconstruction loss, backward, AdamW, random images with 2 boxes"}
    c, fh, fw = net.feature_shape()
    for k in (1, 5, 10):
        r = build_predictor("cpu", scale, k)[0].regressor.train()
        ropt = torch.optim.AdamW(r.parameters(), lr=1e-3)
        xb, yb = torch.rand(batch, k, c, fh, fw), torch.rand(batch, c, fh, fw)

        def r_step(r=r, ropt=ropt, xb=xb, yb=yb):
            ropt.zero_grad(set_to_none=True)
            squared_l2(r(xb), yb).backward()
            ropt.step()

        ms = median_ms(r_step, reps)
        out[f"regressor_k{k}"] = {"samples_per_s": batch / (ms / 1000), "batch": batch,
                                  "how": "squared L2 on cached feature windows, backward, AdamW"}
    m = ManipulationPolicy(("ours",)).nets["ours_right"].train()
    mopt = torch.optim.Adam(m.parameters(), lr=1e-3)
    xm, ym = torch.rand(256, 11), torch.rand(256, 7)

    def m_step():
        mopt.zero_grad(set_to_none=True)
        torch.nn.functional.mse_loss(m(xm), ym).backward()
        mopt.step()

    ms = median_ms(m_step, reps * 5)
    out["manipulation"] = {"samples_per_s": 256 / (ms / 1000), "batch": 256, "how": "one arm's 7-FC MLP, MSE, Adam"}
    out["how"] = f"{torch.get_num_threads()} threads; median step time; data loading excluded"
    return out


def world(size, frames: int) -> dict:
    from ego_lightning.world import make_interaction_clip

    ep = make_interaction_clip(0, "push_trivet", max(30, frames), tuple(size))
    ep.frame(0)
    t = time.perf_counter()
    for i in range(frames):
        ep.frame(i)
    fps = frames / (time.perf_counter() - t)
    return {"frames_per_s": fps, "size": list(size),
            "how": f"Episode.frame over {frames} frames of one clip, 1 process"}


def simulator(scale: str, steps: int, onnx_folder: Path | None = None) -> dict:
    from ego_lightning.classes import ARMS
    from ego_lightning.models.manipulation import ManipulationPolicy
    from ego_lightning.sim.baxter import Baxter
    from ego_lightning.sim.camera import baxter_head_camera
    from ego_lightning.sim.episode import run_episode
    from ego_lightning.sim.policies import FuturePerception, NetworkControl
    from ego_lightning.sim.scene import TaskScene, sample_layout

    steps = max(30, int(steps))  # an episode's clip has at least 30 frames
    pred = build_predictor("cpu", scale, 10)[0]
    size = pred.image_size
    cam = baxter_head_camera()
    robot = Baxter()
    scene = TaskScene(robot, sample_layout("push_trivet", 0, steps, cam, size), cam)
    targets = {a: scene.start_pose[a] for a in ARMS}
    t = time.perf_counter()
    for _ in range(steps):
        scene.step(targets)
        scene.gripper_px()
    physics = steps / (time.perf_counter() - t)
    scene.close()
    out = {"physics_steps_per_s": physics}
    backends = {"torch": pred}
    if onnx_folder is not None:
        from ego_lightning.deploy.runtime import OnnxFutureHandPredictor

        backends["onnx"] = OnnxFutureHandPredictor(onnx_folder, threads=torch.get_num_threads())
    for name, p in backends.items():
        timings: dict = {}
        res = run_episode(robot, "push_trivet", 0, FuturePerception(p), NetworkControl(ManipulationPolicy().eval(),
                          "ours"), num_frames=steps, image_size=size, timings=timings)
        key = "closed_loop" if name == "torch" else f"closed_loop_{name}"
        out[f"{key}_steps_per_s"] = res.steps_per_s
        out[f"{key}_ms_per_step"] = {k: 1000 * v / steps for k, v in timings.items()}
    robot.close()
    return {**out,
            "how": f"{steps} control steps of push_trivet (8 physics steps of 1/240 s each); closed loop: robot-camera "
                   f"frame {size[0]}x{size[1]}, cpu perception K=10 every step (eager; closed_loop_onnx: its ONNX "
                   f"export through ONNX Runtime), m; {torch.get_num_threads()} threads"}


def markdown(rep: dict) -> str:
    m = rep["machine"]
    lines = ["# Benchmark report", "",
             f"{m['cpu']}, {m['cores']} cores, torch {m['torch']}, onnxruntime {m['onnxruntime']}, "
             f"{m['threads']} threads; scale `{rep['scale']}`; {rep['date']}.", "",
             f"sgemm: {rep['sgemm']['gflops']:.1f} GFLOP/s, oneDNN GEMM {rep['sgemm']['onednn_gflops']:.1f} GFLOP/s "
             f"({rep['sgemm']['how']})", "",
             "## Streaming prediction (per frame: decode, resize, g, r, h, drawing, writing)", "",
             "| preset | K | backend | threads | p50 ms | p95 ms | frames/s at p50 | networks alone: p50 ms | "
             "p95 ms | frames/s |", "|---|---|---|---|---|---|---|---|---|---|"]
    for s in rep["streaming"]:
        lines.append(f"| {s['preset']} | {s['k']} | {s['backend']} | {s['threads']} | {s['p50_ms']:.1f} | "
                     f"{s['p95_ms']:.1f} | {s['fps_at_p50']:.1f} | {s['networks_p50_ms']:.1f} | "
                     f"{s['networks_p95_ms']:.1f} | {s['networks_fps_at_p50']:.1f} |")
    lines += ["", "## Networks (batch 1; eager PyTorch unless marked)", "",
              "The matmul ceiling: each conv of the part as one plain matmul of its im2col shape, at the same threads "
              "(a GEMM-based conv cannot beat it).", "",
              "| preset | K | part | ms | GFLOP | GFLOP/s | share of sgemm | share of oneDNN GEMM | matmul ceiling: ms "
              "| share of sgemm |", "|---|---|---|---|---|---|---|---|---|---|"]
    for key, n in rep["networks"].items():
        for part in ("g", "g_folded", "r", "h_head", "h_head_folded"):
            if part not in n:
                continue
            p = n[part]
            c = p.get("matmul_ceiling") or {}
            ceil = f"{c['ms']:.2f} | {100 * c['share_of_sgemm']:.0f} %" if c else " | "
            lines.append(f"| {key} | | {part} | {p['ms']:.2f} | {p['gflop']:.3f} | {p['gflops']:.1f} | "
                         f"{100 * p['share_of_sgemm']:.0f} % | {100 * p['share_of_onednn_gemm']:.0f} % | {ceil} |")
        lines.append(f"| {key} | | h post-processing | {n['h_postprocess']['ms']:.2f} | | | | | | |")
        lines.append(f"| {key} | | h top box per class | {n['h_top_per_class']['ms']:.2f} | | | | | | |")
        for part, p in (n.get("onnx") or {}).items():
            if isinstance(p, dict) and "gflops" in p:
                lines.append(f"| {key} | | {part} (ONNX Runtime) | {p['ms']:.2f} | {p['gflop']:.3f} | "
                             f"{p['gflops']:.1f} | {100 * p['share_of_sgemm']:.0f} % | "
                             f"{100 * p['share_of_onednn_gemm']:.0f} % | | |")
        if n.get("onnx"):
            lines.append(f"| {key} | | h top box per class (numpy) | {n['onnx']['top_per_class']['ms']:.2f} "
                         "| | | | | | |")
    kl = rep["k_latency"]
    lines += ["", "The networks' step of each K in turn on the same frames (eager, folded): " +
              ", ".join(f"{k} {v:.2f} ms ({kl['ratio_to_k1'][k]:.2f}x K=1)" for k, v in kl["p50_ms"].items()) + "."]
    rb = rep["ring_buffer"]
    lines += ["", f"Ring buffer at K={rb['k']}: {rb['ring_buffer_ms']:.1f} ms a frame against {rb['recompute_ms']:.1f} "
              f"ms recomputing the K encodings ({rb['speedup']:.1f}x).", "", "## Training throughput", "",
              "| stage | samples/s | batch |", "|---|---|---|"]
    for k, v in rep["training"].items():
        if isinstance(v, dict):
            lines.append(f"| {k} | {v['samples_per_s']:.1f} | {v['batch']} |")
    s = rep["simulator"]
    lines += ["", f"World generator: {rep['world']['frames_per_s']:.1f} frames/s at "
              f"{rep['world']['size'][0]}x{rep['world']['size'][1]}.",
              f"Simulator: physics {s['physics_steps_per_s']:.0f} steps/s; closed loop, eager perception "
              f"{s['closed_loop_steps_per_s']:.1f} control steps/s (" +
              ", ".join(f"{k} {v:.1f} ms" for k, v in s["closed_loop_ms_per_step"].items()) + ")" +
              (f"; ONNX Runtime perception {s['closed_loop_onnx_steps_per_s']:.1f} control steps/s (" +
               ", ".join(f"{k} {v:.1f} ms" for k, v in s["closed_loop_onnx_ms_per_step"].items()) + ")"
               if "closed_loop_onnx_steps_per_s" in s else "") + ".", ""]
    return "\n".join(lines)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", default="default")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--frames", type=int, default=90, help="frames of the streaming video")
    ap.add_argument("--sim-steps", type=int, default=150)
    ap.add_argument("--paper-size", type=int, nargs=2, default=(640, 360))
    ap.add_argument("--paper-frames", type=int, default=10, help="predicted frames (and repetitions) of the paper "
                                                                    "preset, which is slow on a CPU")
    ap.add_argument("--skip-paper", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "outputs" / "bench")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    from ego_lightning.utils.io import atomic_write_json, atomic_write_text

    rep: dict = {"scale": a.scale, "date": time.strftime("%Y-%m-%d %H:%M"), "machine": machine(a.threads),
                 "section_wall_s": {}}
    clock = [time.perf_counter()]

    def lap(name: str) -> None:
        now = time.perf_counter()
        rep["section_wall_s"][name] = round(now - clock[0], 2)
        clock[0] = now

    rep["sgemm"] = sgemm(max(5, a.reps // 2))
    lap("sgemm")
    rep["networks"], rep["streaming"], preds = {}, [], {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for k in (1, 5, 10):
            pred = preds[k] = build_predictor("cpu", a.scale, k)[0]
            if k == 10:
                onnx_pred = pred
                rep["networks"]["cpu K=10"] = networks(pred, a.reps, rep["sgemm"])
                rep["ring_buffer"] = ring_buffer(pred, a.reps)
            video = tmp / f"clip_{pred.image_size[0]}.mp4"
            if not video.exists():
                _clip_video(video, pred.image_size, a.frames)
            for backend in ("torch", "onnx"):
                rep["streaming"].append({"preset": "cpu", **streaming(pred, video, tmp, backend, a.threads)})
            print(f"streaming cpu K={k}: " + ", ".join(f"{s['backend']} p50 {s['p50_ms']:.1f} ms"
                                                      for s in rep["streaming"][-2:]), flush=True)
            lap(f"cpu_k{k}")
        rep["k_latency"] = k_latency(preds, 10 * a.reps)
        lap("k_latency")
        if not a.skip_paper:
            pred = build_predictor("paper", a.scale, 10, image_size=a.paper_size)[0]
            video = _clip_video(tmp / "paper.mp4", pred.image_size, pred.k - 1 + a.paper_frames)
            rep["streaming"].append({"preset": "paper", **streaming(pred, video, tmp, "torch", a.threads)})
            rep["networks"]["paper K=10"] = networks(pred, a.paper_frames, rep["sgemm"], warmup=1)
            lap("paper_k10")
        net = rep["networks"]["cpu K=10"]
        net["onnx"] = onnx_networks(tmp / "onnx_k10", net, a.reps, a.threads, pred=onnx_pred)
        for part in ("g", "r", "rh", "h_head"):
            net["onnx"][part]["share_of_sgemm"] = net["onnx"][part]["gflops"] / rep["sgemm"]["gflops"]
            net["onnx"][part]["share_of_onednn_gemm"] = net["onnx"][part]["gflops"] / rep["sgemm"]["onednn_gflops"]
        rep["simulator"] = simulator(a.scale, a.sim_steps, tmp / "onnx_k10")
        lap("simulator")
    rep["training"] = training(a.scale, a.reps)
    lap("training")
    rep["world"] = world(build_predictor("cpu", a.scale, 1)[0].image_size, min(60, a.frames))
    lap("world")
    a.out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(a.out / "bench.json", rep)
    md = markdown(rep)
    atomic_write_text(a.out / "bench.md", md)
    print(md)
    print(f"wrote {a.out / 'bench.json'} and {a.out / 'bench.md'}")
    return rep


if __name__ == "__main__":
    main()
