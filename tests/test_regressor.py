"""The future regression network r, its K-windows of cached features, the feature cache, and the module."""

import json

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from ego_lightning.config import CONF_DIR
from ego_lightning.data.features import (
    META_NAME,
    FeatureCache,
    FeatureWindows,
    collate_windows,
    ensure_feature_cache,
)
from ego_lightning.data.videos import ClipInfo, InteractionVideos, write_boxes, write_index
from ego_lightning.models.regressor import FutureRegressor, build_regressor, squared_l2

C_F, H_F, W_F = 8, 5, 8


# ---------------------------------------------------------------------------------------------------- r
@pytest.mark.parametrize("k", [1, 5, 10])
@pytest.mark.parametrize("wide_kernel", ["dense", "dilated"])
def test_shapes_for_each_k_and_both_13x13_variants(k, wide_kernel):
    r = FutureRegressor(C_F, k, width=0.0625, wide_kernel=wide_kernel)
    x = torch.randn(2, k, C_F, H_F, W_F)
    y = r(x)
    assert y.shape == (2, C_F, H_F, W_F)
    assert torch.equal(r(x.flatten(1, 2)), y)  # [B, K*C, H, W] is the same input
    wide = r.body[-2]
    assert wide.in_channels == r.hidden_channels and wide.out_channels == r.wide_channels
    # both variants span 13x13 feature cells
    assert (wide.kernel_size[0] - 1) * wide.dilation[0] + 1 == 13


def test_paper_widths_and_layer_count():
    r = FutureRegressor(256, 10)  # the paper: F 256 channels, K = 10
    convs = [m for m in r.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [256] * 7 + [1024, 256]
    assert convs[0].in_channels == 2560
    assert [c.kernel_size for c in convs[:7]] == [(5, 5)] * 7 and convs[-1].kernel_size == (1, 1)
    dense = FutureRegressor(256, 10, wide_kernel="dense")
    n = lambda m: sum(p.numel() for p in m.parameters())
    assert n(dense) - n(r) == 256 * 1024 * (13 * 13 - 5 * 5)


def test_output_depends_on_every_input_frame_oldest_first():
    torch.manual_seed(0)
    r = FutureRegressor(C_F, 3, width=0.0625)
    x = torch.rand(1, 3, C_F, H_F, W_F, requires_grad=True)
    r(x).sum().backward()
    assert all(float(x.grad[0, i].abs().sum()) > 0 for i in range(3))
    res = FutureRegressor(C_F, 3, width=0.0625, residual=True)
    res.out.weight.data.zero_()
    res.out.bias.data.zero_()
    assert torch.equal(res(x), x[:, -1])  # residual adds the newest map (the last of the window)


def _moving_blobs(n: int, k: int, delta: int, seed: int):
    """Feature windows of one blob per sample crossing the map at its own speed: ``(x [n, k, 1, H, W], y)``."""
    g = torch.Generator().manual_seed(seed)
    cols = torch.arange(W_F, dtype=torch.float32)
    start = torch.rand(n, generator=g) * 2 + 1
    speed = (torch.rand(n, generator=g) - 0.5) * 0.6
    def at(t):  # [n, 1, H, W]: a blob of one row at column start + speed * t
        c = (start + speed * t)[:, None]
        row = torch.exp(-0.5 * ((cols[None] - c) / 0.7) ** 2)
        return row[:, None, None, :].expand(n, 1, H_F, W_F).clone()
    x = torch.stack([at(t) for t in range(k)], 1)
    return x, at(k - 1 + delta)


@pytest.mark.parametrize("options", [{}, {"motion": True, "frame_channels": 2, "history_init": "zero"}])
def test_r_uses_the_older_frames_to_tell_the_speed(options):
    """A blob's speed is seen only over the window: with K=3, r (residual) learns where it will be far better than
    with K=1, with or without the motion input and the shared per-frame conv. (80 steps: K=3's held-out loss is
    0.03x and 0.13x K=1's; at 150 steps 0.003x and 0.02x.)"""
    losses = {}
    for k in (1, 3):
        torch.manual_seed(0)
        r = FutureRegressor(1, k, hidden=32, num_convs=2, wide=32, width=1.0, residual=True, **options)
        opt = torch.optim.Adam(r.parameters(), lr=3e-3)
        for step in range(80):
            x, y = _moving_blobs(32, k, 2, step)
            loss = squared_l2(r(x), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            x, y = _moving_blobs(256, k, 2, 10_000)  # held-out blobs
            losses[k] = float(squared_l2(r(x), y))
    assert losses[3] < 0.7 * losses[1], losses  # an r blind to the older frames scores alike at both K


def test_motion_input_is_the_change_to_the_newest_frame():
    r = FutureRegressor(C_F, 3, width=0.0625, motion=True)
    x = torch.rand(2, 3, C_F, H_F, W_F)
    frames = r.frames_in(x.flatten(1, 2)).view(2, 3, C_F, H_F, W_F)
    assert torch.allclose(frames[:, 0], x[:, 2] - x[:, 0]) and torch.equal(frames[:, 2], x[:, 2])
    still = x[:, 2:].expand(2, 3, C_F, H_F, W_F)
    assert float(r.frames_in(still.flatten(1, 2))[:, : 2 * C_F].abs().max()) == 0.0  # a still scene: zeros
    shared = FutureRegressor(C_F, 3, width=0.0625, frame_channels=2)  # only the older frames are projected
    fin = shared.frames_in(x.flatten(1, 2))
    assert fin.shape == (2, 2 * 2 + C_F, H_F, W_F) and shared.body[0].in_channels == 2 * 2 + C_F
    assert torch.equal(fin[:, -C_F:], x[:, 2])
    assert FutureRegressor(C_F, 1, width=0.0625, frame_channels=2).body[0].in_channels == C_F  # K=1: plain r
    with pytest.raises(ValueError, match="frame_channels"):
        FutureRegressor(C_F, 3, frame_channels=0)


def test_zero_history_init_starts_as_the_k1_network():
    """history_init="zero": at the start the older frames change nothing, so r's output is F_t's alone."""
    torch.manual_seed(0)
    r = FutureRegressor(C_F, 4, width=0.0625, motion=True, frame_channels=3, history_init="zero")
    x = torch.rand(2, 4, C_F, H_F, W_F)
    y = x.clone()
    y[:, :3] = torch.rand(2, 3, C_F, H_F, W_F)  # other older frames, the same newest
    with torch.no_grad():
        assert torch.allclose(r(x), r(y))
    loss = squared_l2(r(x), torch.rand(2, C_F, H_F, W_F))
    loss.backward()
    assert float(r.body[0].weight.grad[:, :9].abs().sum()) > 0  # ... but it learns from them
    with pytest.raises(ValueError, match="history_init"):
        FutureRegressor(C_F, 2, history_init="ones")


def test_bad_config_and_input_are_clear_errors():
    with pytest.raises(ValueError, match="wide_kernel"):
        FutureRegressor(C_F, 2, wide_kernel="13x13")
    with pytest.raises(ValueError, match="model.regressor"):
        build_regressor(C_F, 2, {"hiden": 3})
    with pytest.raises(ValueError, match="K\\*C_F"):
        FutureRegressor(C_F, 2, width=0.0625)(torch.zeros(1, 3 * C_F, H_F, W_F))


def test_squared_l2_is_summed_per_sample_and_averaged_over_batch():
    a = torch.zeros(2, 2, 3, 3)
    b = torch.ones(2, 2, 3, 3)
    b[1] *= 2
    assert float(squared_l2(a, b)) == pytest.approx((18 + 72) / 2)


# ---------------------------------------------------------------------------------------------------- windows
def _fake_cache(tmp_path, lengths):
    """A feature cache whose frame t of clip c holds the value t everywhere (so windows reveal their frames)."""
    folder = tmp_path / "cache"
    folder.mkdir()
    for c, n in lengths.items():
        np.save(folder / f"{c}.npy", np.broadcast_to(np.arange(n, dtype=np.float16)[:, None, None, None],
                                                   (n, C_F, H_F, W_F)).copy())
    (folder / META_NAME).write_text(json.dumps({"key": "x", "clips": lengths, "feature_shape": [C_F, H_F, W_F]}))
    return FeatureCache(folder)


@pytest.mark.parametrize("k,delta", [(1, 30), (5, 30), (10, 30), (3, 7)])
def test_window_and_target_alignment(tmp_path, k, delta):
    cache = _fake_cache(tmp_path, {"a": 60})
    ds = FeatureWindows(cache, ["a"], k, delta)
    assert len(ds) == 60 - delta - k + 1
    for i in (0, len(ds) - 1):
        it = ds[i]
        t = it["frame"]
        assert it["inputs"].shape == (k, C_F, H_F, W_F)
        assert [float(v) for v in it["inputs"][:, 0, 0, 0]] == list(range(t - k + 1, t + 1))  # oldest first
        assert it["target_frame"] == t + delta and float(it["target"][0, 0, 0]) == t + delta
    assert ds[0]["frame"] == k - 1 and ds[len(ds) - 1]["target_frame"] == 59


def test_a_k_sweep_with_one_first_frame_is_scored_on_the_same_targets(tmp_path):
    """K=1 would otherwise be scored on each clip's first K-1 frames too, which K=10 cannot see: unpaired."""
    cache = _fake_cache(tmp_path, {"a": 60, "b": 75})
    targets = {k: [(w[0], w[2]) for w in FeatureWindows(cache, ["a", "b"], k, 30, first_frame=9).windows]
               for k in (1, 5, 10)}
    assert targets[1] == targets[5] == targets[10]
    assert [(w[0], w[2]) for w in FeatureWindows(cache, ["a", "b"], 1, 30).windows] != targets[1]
    assert FeatureWindows(cache, ["a"], 1, 30, first_frame=9)[0]["frame"] == 9
    assert FeatureWindows(cache, ["a"], 10, 30, first_frame=3)[0]["frame"] == 9  # never before a full window


def test_window_start_reading_counts_delta_from_the_first_frame(tmp_path):
    cache = _fake_cache(tmp_path, {"a": 50})
    it = FeatureWindows(cache, ["a"], 10, 30, delta_from="window_start")[0]
    assert [float(v) for v in it["inputs"][:, 0, 0, 0]] == list(range(10)) and it["target_frame"] == 30


def test_short_clips_are_skipped_with_a_count(tmp_path, caplog):
    cache = _fake_cache(tmp_path, {"long": 60, "short1": 20, "short2": 39})
    with caplog.at_level("WARNING"):
        ds = FeatureWindows(cache, ["long", "short1", "short2"], 10, 30, split="train")
    assert ds.skipped == ["short1", "short2"]
    assert "skipped 2 of 3 clips" in caplog.text
    assert {w[0] for w in ds.windows} == {"long"}
    from ego_lightning.utils.errors import UserError

    with pytest.raises(UserError, match="data.k=10: no val clip has the 40 frames a window needs.*the longest has 20"):
        FeatureWindows(cache, ["short1"], 10, 30, split="val")


def test_collate_keeps_metadata_as_lists(tmp_path):
    cache = _fake_cache(tmp_path, {"a": 45})
    ds = FeatureWindows(cache, ["a"], 2, 30, gt={"a": {32: [{"hand": "my_left", "box": [0, 0, 4, 4]}]}},
                        sizes={"a": (64, 36)})
    b = collate_windows([ds[0], ds[1]])
    assert b["inputs"].shape == (2, 2, C_F, H_F, W_F) and b["target"].shape == (2, C_F, H_F, W_F)
    assert b["frame"] == [1, 2] and b["gt"][0] == [] and b["gt"][1][0]["hand"] == "my_left"
    assert b["image_size"] == [(64, 36), (64, 36)]


# ---------------------------------------------------------------------------------------------------- cache
def _hand_net_hparams():
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["+experiment=hand_net", "scale=tiny"])
    m = OmegaConf.to_container(cfg.model, resolve=True)
    return {k: m[k] for k in ("backbone", "autoencoder", "detector", "image_size")}


def make_hand_net(seed=0):
    """The tiny scale's hand network with random weights (the feature cache only needs some g)."""
    from ego_lightning.models.hand_net import HandNet

    torch.manual_seed(seed)
    return HandNet.from_config(**_hand_net_hparams()).eval()


def _videos(tmp_path, lengths, size=(128, 72)):
    root = tmp_path / "videos"
    (root / "clips").mkdir(parents=True)
    rng = np.random.default_rng(0)
    import cv2

    for c, n in lengths.items():
        d = root / "clips" / c
        d.mkdir()
        for t in range(n):
            cv2.imwrite(str(d / f"frame_{t:06d}.jpg"), rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8))
        write_boxes(root / "boxes" / f"{c}.csv", {t: [{"hand": "my_right", "box": [10, 10, 40, 40]}] for t in range(n)})
    write_index(root, [ClipInfo(c, "clear_table", 30.0, n) for c, n in lengths.items()])
    return InteractionVideos(root)


def test_feature_cache_is_reused_and_invalidated_when_g_changes(tmp_path):
    from ego_lightning.utils.hashing import state_digest

    videos = _videos(tmp_path, {"c0": 6, "c1": 4})
    net = make_hand_net(seed=0)

    def cache_of(n, vids=videos, **kw):
        return ensure_feature_cache(vids, n.g, state_digest(n.state_dict()), tmp_path / "feat", (128, 72), **kw)

    cache, secs, reused = cache_of(net, batch_size=4)
    assert not reused and secs > 0
    assert cache.features("c0").shape == (6, *cache.feature_shape) and cache.clips == {"c0": 6, "c1": 4}
    again, secs2, reused2 = cache_of(net)
    assert reused2 and secs2 == 0 and again.folder == cache.folder
    # the features are g of the frames
    frame = torch.from_numpy(videos.frames("c1")[2]).permute(2, 0, 1)[None]
    with torch.no_grad():
        np.testing.assert_allclose(cache.features("c1")[2], net.g(frame)[0].numpy(), rtol=1e-2, atol=1e-2)
    # the same weights in another module (as a regressor checkpoint holds them) find the same cache
    copy = make_hand_net(seed=5)
    copy.load_state_dict(net.state_dict())
    assert cache_of(copy)[0].folder == cache.folder
    # other weights give a new cache
    other, _, reused3 = cache_of(make_hand_net(seed=1))
    assert not reused3 and other.folder != cache.folder
    assert not np.allclose(other.features("c0")[0], cache.features("c0")[0])
    # changed data (a new index) gives a new cache too
    write_index(videos.root, [ClipInfo("c0", "clear_table", 30.0, 5)])
    third, _, reused4 = cache_of(net, InteractionVideos(videos.root))
    assert not reused4 and third.folder not in (cache.folder, other.folder)


# ---------------------------------------------------------------------------------------------------- module
def _module(k=2, **kw):
    from ego_lightning.modules.regressor import FutureRegressorModule

    return FutureRegressorModule(k=k, delta=30, regressor={"width": 0.0625}, hand_net=make_hand_net(), **kw)


def test_module_freezes_g_and_h_and_optimises_only_r():
    m = _module()
    m.train()
    assert not m.hand_net.training and all(not p.requires_grad for p in m.hand_net.parameters())
    assert m.regressor.training
    opt = torch.optim.AdamW(m.regressor.parameters())
    assert sum(p.numel() for g in opt.param_groups for p in g["params"]) == sum(
        p.numel() for p in m.regressor.parameters())


def test_future_hand_predictor_is_h_of_r_of_g_and_warms_up_on_k_real_frames():
    """step() (one g pass per frame, ring buffer) gives the same boxes as the whole window at once, and nothing
    until K frames have been seen; boxes come back in the pixels of the frames given."""
    m = _module(k=3).eval()
    p = m.predictor
    frames = torch.randint(0, 255, (5, 3, 144, 256), dtype=torch.uint8)  # twice the network's 128x72
    outs = [p.step(f.permute(1, 2, 0).numpy()) for f in frames]
    assert outs[:2] == [None, None] and p.frames_seen == 5 and not p.warming_up
    for t in (2, 4):
        whole = p.predict_frames(frames[t - 2 : t + 1])[0]
        assert torch.allclose(outs[t]["boxes"], whole["boxes"], atol=1e-3)
        assert torch.equal(outs[t]["labels"], whole["labels"])
    with torch.no_grad():
        f = p.features(frames[2:5])
        net_plane = p.detect(p.regress(f[None]))[0]["boxes"]
    assert torch.allclose(outs[4]["boxes"], net_plane * torch.tensor([2.0, 2.0, 2.0, 2.0]), atol=1e-3)
    p.reset()
    assert p.warming_up and p.step(frames[0].permute(1, 2, 0).numpy()) is None
    with pytest.raises(ValueError, match="K=3"):
        p.predict_frames(torch.zeros(1, 2, 3, 72, 128))


def test_head_loss_is_zero_on_the_true_map_and_its_gradient_reaches_the_prediction_only():
    """The optional head loss compares what the frozen h says on r's map with what it says on the true future map:
    zero on that map, positive elsewhere, and following its gradient moves h's outputs on the prediction towards
    h's outputs on the truth."""
    from ego_lightning.models.future import FutureHandPredictor

    net = make_hand_net(seed=0).requires_grad_(False)
    c, h, w = net.feature_shape()
    p = FutureHandPredictor(net, FutureRegressor(c, 2, width=0.0625), 2)
    torch.manual_seed(1)
    target = torch.rand(2, c, h, w)
    assert float(p.head_loss(target, target)) == pytest.approx(0.0, abs=1e-4)
    pred = torch.rand(2, c, h, w, requires_grad=True)
    first = p.head_loss(pred, target)
    assert float(first) > 1e-3
    opt = torch.optim.Adam([pred], lr=0.05)
    for _ in range(20):
        opt.zero_grad()
        p.head_loss(pred, target).backward()
        opt.step()
    assert float(p.head_loss(pred, target)) < 0.5 * float(first)
    assert all(q.grad is None for q in net.parameters())


def test_hypotheses_keep_two_futures_sharp_where_one_map_gives_their_mean():
    """Half the windows end in future A, half in B, and the input does not say which (the timing of a reach, say).
    r of the paper (one map, L2) answers with the mean of A and B, in which a hand is half there; with two hypotheses
    one becomes A and the other B. Where the input does tell (a cue in the newest map), the selector picks the right
    one and ``forward`` returns it, so h sees a whole hand."""
    from ego_lightning.models.regressor import hypotheses_loss

    torch.manual_seed(0)
    a, b = torch.zeros(C_F, H_F, W_F), torch.zeros(C_F, H_F, W_F)
    a[0, 1, 2], b[0, 3, 6] = 4.0, 4.0  # a hand here, or there
    n = 16
    which = torch.arange(n) % 2
    target = torch.where(which.view(n, 1, 1, 1).bool(), b, a)
    x = torch.zeros(n, 2, C_F, H_F, W_F)

    def fit(m, x):
        r = FutureRegressor(C_F, 2, width=0.0625, num_convs=2, hypotheses=m)
        opt = torch.optim.Adam(r.parameters(), lr=3e-3)
        for _ in range(300):
            opt.zero_grad()
            hyps, logits = r.forward_hypotheses(x)
            if m == 1:
                loss = squared_l2(hyps[:, 0], target)
            else:
                wta, sel, _ = hypotheses_loss(hyps, logits, target, epsilon=0.05)
                loss = wta + sel
            loss.backward()
            opt.step()
        return r

    one = fit(1, x)
    with torch.no_grad():
        mean = one(x[:1])[0]
    assert torch.allclose(mean, (a + b) / 2, atol=0.3)  # half a hand in each place
    two = fit(2, x)
    with torch.no_grad():
        hyps, _ = two.forward_hypotheses(x[:1])
    got = sorted(((h - a).abs().max().item(), (h - b).abs().max().item()) for h in hyps[0])
    assert got[0][0] < 0.5 and got[1][1] < 0.5  # one hypothesis is A, the other B
    cued = x.clone()
    cued[:, -1, 1, 0, 0] = which.float() * 3.0  # now the newest map tells which future comes
    two = fit(2, cued)
    with torch.no_grad():
        picked = two(cued)
    err = (picked - target).flatten(1).abs().amax(1)
    assert float((err < 0.5).float().mean()) >= 0.9  # the selected map is the true future, not their mean


def test_one_hypothesis_is_the_paper_r_and_stored_checkpoints_still_load():
    """hypotheses=1 has the same parameters as before the option (no selector, one output map), so every stored r
    loads; M > 1 is refused below 1 and forward gives one map of the same shape."""
    r1 = FutureRegressor(C_F, 3, width=0.0625)
    assert not any(k.startswith("selector") for k in r1.state_dict())
    assert r1.state_dict()["out.weight"].shape[0] == C_F
    r4 = FutureRegressor(C_F, 3, width=0.0625, hypotheses=4)
    x = torch.randn(2, 3, C_F, H_F, W_F)
    assert r4(x).shape == (2, C_F, H_F, W_F)
    hyps, logits = r4.forward_hypotheses(x)
    assert hyps.shape == (2, 4, C_F, H_F, W_F) and logits.shape == (2, 4)
    assert torch.equal(r4(x), hyps[torch.arange(2), logits.argmax(1)])
    with pytest.raises(ValueError, match="hypotheses"):
        FutureRegressor(C_F, 3, hypotheses=0)


@pytest.mark.parametrize("judge", ["features", "hands"])
def test_the_module_trains_every_hypothesis_part_and_the_selector(judge):
    """With ``hypotheses`` > 1 a training step of the module reaches r's body, its M outputs and the selector (the
    selector through its own loss only), whichever way the winner is judged, and validation's ``forward`` gives one
    map per window; an unknown judge is a clear error."""
    from ego_lightning.modules.regressor import FutureRegressorModule

    with pytest.raises(ValueError, match="wta_judge"):
        FutureRegressorModule(k=2, regressor={"width": 0.0625, "hypotheses": 3}, hand_net=make_hand_net(),
                              wta_judge="boxes")
    m = FutureRegressorModule(k=2, delta=30, regressor={"width": 0.0625, "hypotheses": 3}, hand_net=make_hand_net(),
                              wta_judge=judge)
    m.train()
    c, h, w = m.hand_net.feature_shape()
    batch = {"inputs": torch.rand(4, 2, c, h, w), "target": torch.rand(4, c, h, w)}
    m.log = lambda *a, **k: None  # no trainer here to log to
    loss = m.training_step(batch, 0)
    loss.backward()
    r = m.regressor
    assert torch.isfinite(loss)
    assert r.selector.fc.weight.grad.abs().sum() > 0 and r.out.weight.grad.abs().sum() > 0
    assert r.body[0].weight.grad.abs().sum() > 0
    assert m(batch["inputs"]).shape == (4, c, h, w)


def test_a_weight_average_is_saved_as_r_and_a_resumed_fit_gets_the_trained_weights_back():
    """With ``ema_decay`` the module averages r over its steps; a checkpoint stores the average where r is read from
    and the trained weights beside it; loading it to go on fitting puts them back, loading it to test does not."""
    from types import SimpleNamespace

    from ego_lightning.modules.regressor import FutureRegressorModule

    with pytest.raises(ValueError, match="ema_decay"):
        _module(ema_decay=1.0)
    m = _module(ema_decay=0.5)
    c, h, w = m.hand_net.feature_shape()
    opt = torch.optim.SGD(m.regressor.parameters(), lr=0.1)
    for _ in range(3):
        opt.zero_grad()
        squared_l2(m(torch.rand(2, 2, c, h, w)), torch.rand(2, c, h, w)).backward()
        opt.step()
        m.on_train_batch_end(None, None, 0)
    trained = {k: v.clone() for k, v in m.regressor.state_dict().items()}
    average = {k: v.clone() for k, v in m.regressor_ema.module.state_dict().items()}
    assert int(m.regressor_ema.n_averaged) == 3 and any(not torch.equal(trained[k], average[k]) for k in trained)
    ckpt = {"state_dict": m.state_dict()}
    m.on_save_checkpoint(ckpt)
    for k in trained:
        assert torch.equal(ckpt["state_dict"]["predictor.regressor." + k], average[k])
        assert torch.equal(ckpt["state_dict"]["regressor_ema.module." + k], trained[k])
    for fn, expect in (("test", average), ("fit", trained)):
        other = _module(ema_decay=0.5)
        other._trainer = SimpleNamespace(state=SimpleNamespace(fn=fn))
        loaded = {"state_dict": dict(ckpt["state_dict"])}
        FutureRegressorModule.on_load_checkpoint(other, loaded)
        other.load_state_dict(loaded["state_dict"])
        assert all(torch.equal(other.regressor.state_dict()[k], expect[k]) for k in expect), fn


def test_coordinate_maps_tell_r_where_it_is_and_are_off_by_default():
    """``coords``: two maps of the cells' x and y (−1 … 1) join the first layer's input, so r is no longer blind to
    where on the map a cell is (a zero input gives an output that varies over the map, where without them every cell
    away from the border sees the same zeros); without the option r has the parameters of before."""
    from ego_lightning.models.regressor import coordinate_maps, receptive_field

    grid = coordinate_maps(torch.zeros(1, 1, 3, 5))[0, 1:]
    assert torch.allclose(grid[0, 0], torch.linspace(-1, 1, 5))
    assert torch.allclose(grid[1, :, 0], torch.linspace(-1, 1, 3))
    plain = FutureRegressor(C_F, 2, width=0.0625)
    with_xy = FutureRegressor(C_F, 2, width=0.0625, coords=True)
    assert with_xy.body[0].weight.shape[1] == plain.body[0].weight.shape[1] + 2
    assert set(plain.state_dict()) == set(with_xy.state_dict())
    torch.manual_seed(0)
    x = torch.zeros(1, 2, C_F, 60, 60)
    half = receptive_field() // 2  # cells farther than this from the border never see the zero padding
    inner = (slice(None), slice(None), slice(half + 1, 59 - half), slice(half + 1, 59 - half))
    for r, varies in ((plain, False), (with_xy, True)):
        with torch.no_grad():
            y = r(x)[inner]
        assert (y.std(dim=(2, 3)).max() > 1e-6) == varies


def test_cell_attention_starts_as_identity_and_reads_the_whole_map_in_one_block():
    """``attention_heads``: one self-attention block over the cells after the 5×5 layers. It starts as the identity
    (r's output is that of r without it, given the same conv weights), once trained a cell's output depends on a cell
    at the far corner within that one block, and its queries know the cells' places (a uniform map gives a varying
    output); a head count that does not divide r's channels is a clear error."""
    from ego_lightning.models.regressor import CellAttention

    torch.manual_seed(0)
    plain = FutureRegressor(C_F, 2, width=0.0625)
    attn = FutureRegressor(C_F, 2, width=0.0625, attention_heads=4)
    blocks = [m for m in attn.body if isinstance(m, CellAttention)]
    assert len(blocks) == 1
    convs = lambda r: [m for m in [*r.body, r.out] if isinstance(m, torch.nn.Conv2d)]  # noqa: E731
    for a, b in zip(convs(attn), convs(plain), strict=True):
        a.load_state_dict(b.state_dict())
    x = torch.randn(2, 2, C_F, H_F, W_F)
    with torch.no_grad():
        assert torch.allclose(attn(x), plain(x), atol=1e-6)
    block = CellAttention(16, 4)
    torch.nn.init.normal_(block.attn.out_proj.weight)
    z = torch.randn(1, 16, 9, 16)
    z2 = z.clone()
    z2[0, :, 0, 0] += 3.0
    with torch.no_grad():
        assert (block(z2) - block(z))[0, :, 8, 15].abs().max() > 1e-4
        flat = block(torch.ones(1, 16, 9, 16))
    assert flat.std(dim=(2, 3)).max() > 1e-6
    with pytest.raises(ValueError, match="attention_heads"):
        FutureRegressor(C_F, 2, width=0.0625, attention_heads=3)


def test_a_future_head_learns_to_read_r_s_maps_on_held_out_windows_and_leaves_h_and_the_present_alone():
    """``model.future_head``: a copy of h trained on pairs (r's map, the true future map) with no labels. Here r's
    maps are the true maps blurred and dimmed (what an L2 regressor gives): after training, the future head agrees
    with h-on-the-truth better than h itself does, on pairs it never saw. Only its h moves (exactly the modules
    :meth:`HandNet.h_modules` names); h, g and the present's detections stay as they were, and no gradient reaches r's
    map."""
    from ego_lightning.models.future import FutureHandPredictor, _disagreement, make_future_head

    net = make_hand_net(seed=0).requires_grad_(False)
    c, h, w = net.feature_shape()
    head = make_future_head(net)
    probe = head.head_outputs(torch.rand(1, c, h, w))
    (probe["cls_logits"].sum() + probe["bbox_regression"].sum()).backward()
    moved = {id(q) for q in head.parameters() if q.grad is not None}
    assert moved == {id(q) for m in head.h_modules() for q in m.parameters()}
    assert moved and len(moved) < len(list(head.parameters()))  # g's parameters are not h's
    head.zero_grad(set_to_none=True)
    p = FutureHandPredictor(net, FutureRegressor(c, 2, width=0.0625), 2, future_head=head)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    g_before = {k: v.clone() for k, v in head.state_dict().items()
                if k.startswith(("backbone.trunk", "autoencoder.encoder"))}
    blur = torch.nn.AvgPool2d(3, stride=1, padding=1)

    def pairs(seed, n):
        gen = torch.Generator().manual_seed(seed)
        truth = torch.rand(n, c, h, w, generator=gen) * 4
        return 0.3 * blur(truth), truth

    held_pred, held_truth = pairs(99, 16)
    now = torch.rand(2, c, h, w)
    present = p.detect(now)
    with torch.no_grad():
        base = float(_disagreement(net, net, held_pred, held_truth).mean())
    opt = torch.optim.Adam([q for q in head.parameters() if q.requires_grad], lr=1e-3)
    for step in range(80):
        fhat, truth = pairs(step, 8)
        fhat.requires_grad_(True)
        opt.zero_grad()
        p.future_head_loss(fhat, truth).backward()
        opt.step()
        assert fhat.grad is None  # the future head reads r's map detached
    with torch.no_grad():
        learned = float(_disagreement(net, head, held_pred, held_truth).mean())
    assert learned < 0.5 * base
    assert all(torch.equal(v, before[k]) for k, v in net.state_dict().items())
    assert all(torch.equal(head.state_dict()[k], v) for k, v in g_before.items())
    again = p.detect(now)
    assert all(torch.equal(a["scores"], b["scores"]) for a, b in zip(present, again))
    assert not torch.equal(p.detect(held_pred[:1], future=True)[0]["scores"][:5],
                           p.detect(held_pred[:1])[0]["scores"][:5])
    with pytest.raises(RuntimeError, match="future head"):
        FutureHandPredictor(net, FutureRegressor(c, 2, width=0.0625), 2).future_head_loss(held_pred, held_truth)
