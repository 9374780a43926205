"""Hand representation network f = h∘g: default boxes, matching, g/h split, augmentation, bad input, learning."""

from __future__ import annotations

import logging
import os
import time

import numpy as np
import pytest
import torch
from torchvision import tv_tensors
from torchvision.ops import box_convert, box_iou

from ego_lightning.classes import FLIP_SWAP, HAND_CLASSES, label_of
from ego_lightning.data.transforms import HorizontalFlipSwap, IoUCrop, SSDTrainTransform
from ego_lightning.evaluation.metrics import apply_threshold, choose_score_threshold, evaluate
from ego_lightning.models.anchors import HandDefaultBoxes
from ego_lightning.models.backbones import narrow_vgg_backbone, spatial_output_size
from ego_lightning.models.hand_net import HandNet
from ego_lightning.modules.hand_net import frame_record, top_per_class

CPU_BACKBONE = {
    "name": "narrow_vgg",
    "trunk_layers": [[16, 2], [32, 2], [32, 1], [64, 2], [64, 1]],
    "num_extra": 3,
    "extra_channels": 64,
    "default_boxes": {"aspect_ratios": [[2], [2, 3], [2, 3], [2]], "min_ratio": 0.1, "max_ratio": 0.6},
}
CPU_AE = {"width": 0.125, "batch_norm": True, "residual": True}


@pytest.fixture(autouse=True)
def _threads():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def tiny_net(size=(128, 72), **detector) -> HandNet:
    torch.manual_seed(0)
    return HandNet.from_config(CPU_BACKBONE, CPU_AE, detector, size)


def skin_blob_images(n: int, size=(128, 72), seed: int = 0, empty_every: int = 0):
    """Images with skin-coloured ellipses as hands, class given by position (my_* low, *_left on the left)."""
    import cv2

    w, h = size
    rng = np.random.default_rng(seed)
    images, targets = [], []
    for k in range(n):
        img = np.full((h, w, 3), rng.integers(60, 140, 3), np.uint8)
        boxes, labels = [], []
        if not (empty_every and k % empty_every == empty_every - 1):
            for name in HAND_CLASSES:
                if labels and rng.random() < 0.25:
                    continue
                left, mine = name.endswith("left"), name.startswith("my")
                cx = (0.25 if left else 0.75) * w + rng.uniform(-0.1, 0.1) * w
                cy = (0.72 if mine else 0.28) * h + rng.uniform(-0.08, 0.08) * h
                ax, ay = rng.uniform(0.07, 0.12) * w, rng.uniform(0.12, 0.2) * h
                cv2.ellipse(img, (int(cx), int(cy)), (int(ax), int(ay)), 0, 0, 360, (224, 172, 138), -1)
                boxes.append([cx - ax, cy - ay, cx + ax, cy + ay])
                labels.append(label_of(name))
        images.append(torch.from_numpy(img).permute(2, 0, 1).float() / 255.0)
        targets.append({
            "boxes": torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4),
            "labels": torch.tensor(labels, dtype=torch.int64),
            "video_id": f"video{k % 2}",
            "frame_num": k,
        })
    return torch.stack(images), targets


# ------------------------------------------------------------------------------------------ default boxes
def test_default_boxes_non_square_count_and_centres():
    w, h = 256, 144
    grids = [(18, 32), (9, 16), (5, 8), (3, 4)]
    ars = [[2], [2, 3], [2, 3], [2]]
    gen = HandDefaultBoxes(ars, min_ratio=0.1, max_ratio=0.6, square_pixels=True)
    boxes = gen.for_size((h, w), grids, batch=2)
    assert len(boxes) == 2 and torch.equal(boxes[0], boxes[1])
    per_loc = [2 + 2 * len(a) for a in ars]
    counts = [gh * gw * n for (gh, gw), n in zip(grids, per_loc)]
    assert boxes[0].shape == (sum(counts), 4)
    c = box_convert(boxes[0], "xyxy", "cxcywh")
    assert (c[:, 0] > 0).all() and (c[:, 0] < w).all() and (c[:, 1] > 0).all() and (c[:, 1] < h).all()
    start = 0
    for (gh, gw), n, cnt in zip(grids, per_loc, counts):
        part = c[start:start + cnt]
        start += cnt
        # One set of boxes per feature map: exactly the map's cell centres, each with n box shapes.
        xs = (torch.arange(gw) + 0.5) * w / gw
        ys = (torch.arange(gh) + 0.5) * h / gh
        want = torch.stack(torch.meshgrid(ys, xs, indexing="ij"), -1).reshape(-1, 2).flip(-1)
        got = part[:, :2].reshape(gh * gw, n, 2)
        assert torch.allclose(got, want[:, None, :].expand(-1, n, -1), atol=1e-3)
        # the aspect-1 box is square in pixels on a 16:9 image (no H/W mix-up)
        assert torch.allclose(part[0, 2], part[0, 3], atol=1e-3)
        # an aspect-2 box is twice as wide as high in pixels (unless clipped to the image)
        wd, ht = part[2, 2], part[2, 3]
        assert torch.isclose(wd / ht, torch.tensor(2.0), atol=1e-3) or wd >= w - 1e-3 or ht >= h - 1e-3


def test_model_default_boxes_match_head_outputs_on_16_9():
    net = tiny_net((256, 144)).eval()
    with torch.no_grad():
        head, anchors, hw = net.h_raw(net.g(torch.rand(1, 3, 144, 256)))
    assert hw == (144, 256)
    assert head["cls_logits"].shape[1] == head["bbox_regression"].shape[1] == anchors[0].shape[0]
    assert anchors[0].shape[0] == net.num_default_boxes()


def test_trunk_size_formula_matches_forward():
    bb = narrow_vgg_backbone()
    for hw in [(144, 256), (141, 250), (72, 128), (37, 61)]:
        with torch.no_grad():
            out = bb.trunk(torch.zeros(1, 3, *hw))
        assert tuple(out.shape[-2:]) == spatial_output_size(bb.trunk, hw)


# ------------------------------------------------------------------------------------------ matching
def test_matching_gives_every_ground_truth_a_prior():
    net = tiny_net((256, 144))
    anchors = net.ssd.anchor_generator.for_size((144, 256), net._grid_sizes((144, 256)))[0]
    gt = torch.tensor([
        [10.0, 100.0, 60.0, 143.0],    # my_left-like box at the bottom edge
        [200.0, 90.0, 250.0, 140.0],
        [120.0, 10.0, 124.0, 14.0],    # tiny: no prior reaches IoU 0.5
        [0.0, 60.0, 255.0, 70.0],      # very elongated
        [100.0, 20.0, 140.0, 60.0],
    ])
    iou = box_iou(gt, anchors)
    assert iou[2].max() < 0.5  # the case the best-prior rule exists for
    matches = net.ssd.proposal_matcher(iou)
    assert matches.shape == (anchors.shape[0],)
    assert set(range(len(gt))) <= set(matches[matches >= 0].tolist())
    # and priors with IoU > 0.5 match their best ground truth
    strong = iou.max(0).values >= 0.5
    assert (matches[strong] >= 0).all()


# ------------------------------------------------------------------------------------------ g and h
@pytest.mark.parametrize("size", [(128, 72), (250, 141)])
def test_h_of_g_equals_torchvision_full_forward(size):
    w, h = size
    net = tiny_net(size).eval()
    x = torch.rand(2, 3, h, w)
    with torch.no_grad():
        f = net.g(x)
        assert tuple(f.shape) == (2, *net.feature_shape())
        split = net.h(f, (w, h))
        full = net.ssd(list(x))  # torchvision's own SSD.forward on the same modules
        mine = net(x)
    for a, b, c in zip(split, full, mine):
        assert len(a["boxes"]) > 0
        for k in ("boxes", "scores", "labels"):
            assert torch.equal(a[k], b[k]) and torch.equal(a[k], c[k])


def test_top_per_class_is_the_best_box_of_each_class_that_h_gives():
    """The robot's fast path (one argmax per class, four decodes) finds the box h's post-processing ranks first in
    each class, in the network's plane and in a frame's own pixels."""
    from ego_lightning.models.future import FutureHandPredictor
    from ego_lightning.models.regressor import FutureRegressor

    net = tiny_net((128, 72)).eval()
    net.ssd.detections_per_img = 100_000  # so no class's best box is cut by the count of the others'
    with torch.no_grad():
        f = net.g(torch.rand(3, 3, 72, 128))
        tops = net.top_per_class(f)
        for det, top in zip(net.h(f), tops):
            want = FutureHandPredictor.top_per_class(det)
            assert set(top) == set(want) and len(top) == len(HAND_CLASSES)
            for name, (box, score) in want.items():
                assert top[name][1] == pytest.approx(score, abs=1e-6)
                np.testing.assert_allclose(top[name][0], box, atol=1e-4)
        pred = FutureHandPredictor(net, FutureRegressor(net.feature_shape()[0], 1, hidden=8, num_convs=1, wide=8), 1)
        frame = (np.random.default_rng(0).random((144, 256, 3)) * 255).astype(np.uint8)
        fast = pred.step_top(frame)
        slow = pred.top_per_class(pred.step(frame))
        assert set(fast) == set(slow)
        for name in slow:
            np.testing.assert_allclose(fast[name][0], slow[name][0], atol=1e-3)
        assert set(pred.current_top()) == set(pred.top_per_class(pred.current_detections()))


def test_paper_preset_shapes():
    net = HandNet.from_config(
        {"name": "vgg16", "pretrained": False,
         "default_boxes": {"aspect_ratios": [[2], [2, 3], [2, 3], [2, 3], [2], [2]],
                           "scales": [0.1, 0.2, 0.37, 0.54, 0.71, 0.88, 1.05]}},
        {"width": 1.0}, {}, (640, 360),
    )
    ae = net.autoencoder
    assert ae.encoder_channels == [512, 256, 128, 64, 256] and ae.decoder_channels == [256, 64, 128, 256, 512]
    convs = [m for m in ae.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d))]
    assert len(convs) == 10 and all(m.kernel_size == (5, 5) for m in convs)
    assert [m.stride for m in convs] == [(1, 1)] * 4 + [(2, 2)] * 2 + [(1, 1)] * 4
    assert not any(isinstance(m, torch.nn.MaxPool2d) for m in ae.modules())
    assert net.feature_shape() == (256, 23, 40)
    assert net.feature_shape((1280, 720)) == (256, 45, 80)
    with torch.no_grad():
        f = net.autoencoder.encode(torch.zeros(1, 512, 45, 80))
    assert tuple(f.shape[1:]) == net.feature_shape()


# ------------------------------------------------------------------------------------------ augmentation
def _target(boxes, labels, hw):
    return {"boxes": tv_tensors.BoundingBoxes(torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4),
                                              format="XYXY", canvas_size=hw),
            "labels": torch.tensor(labels, dtype=torch.int64), "image_id": "v/1"}


def test_flip_swaps_labels_with_boxes():
    h, w = 72, 128
    img = torch.zeros(3, h, w, dtype=torch.uint8)
    img[:, 50:60, 10:20] = 255  # a marked patch on the left
    boxes = [[10, 50, 20, 60], [100, 5, 120, 30], [60, 10, 70, 20], [0, 0, 5, 5]]
    labels = [label_of(n) for n in HAND_CLASSES]
    out_img, out = HorizontalFlipSwap(1.0).flip(tv_tensors.Image(img), _target(boxes, labels, (h, w)))
    assert out_img[:, 50:60, w - 20:w - 10].eq(255).all() and out_img[:, 50:60, 10:20].eq(0).all()
    want = torch.tensor([[w - b[2], b[1], w - b[0], b[3]] for b in boxes], dtype=torch.float32)
    assert torch.allclose(torch.as_tensor(out["boxes"]), want)
    assert [HAND_CLASSES[i - 1] for i in out["labels"].tolist()] == [FLIP_SWAP[n] for n in HAND_CLASSES]
    # the full transform with only the flip on does the same, and keeps the other keys
    t = SSDTrainTransform((w, h), photometric_p=0, expand_p=0, crop_p=0, flip_p=1.0)
    img2, out2 = t(tv_tensors.Image(img), _target(boxes, labels, (h, w)))
    assert torch.equal(out2["labels"], out["labels"]) and out2["image_id"] == "v/1"
    assert torch.allclose(torch.as_tensor(out2["boxes"]), want)


def test_train_transform_keeps_size_and_handles_empty_images():
    torch.manual_seed(0)
    h, w = 144, 256
    t = SSDTrainTransform((w, h), expand_p=0.5, crop_p=1.0)
    img = tv_tensors.Image(torch.randint(0, 255, (3, h, w), dtype=torch.uint8))
    for n in (2, 0):
        for _ in range(15):
            out_img, out = t(img, _target([[10, 20, 60, 80], [100, 50, 150, 140]][:n], [1, 3][:n], (h, w)))
            assert tuple(out_img.shape) == (3, h, w) and out_img.dtype == torch.uint8
            b = torch.as_tensor(out["boxes"])
            assert b.shape == (len(out["labels"]), 4)
            if n == 0:
                assert len(b) == 0
            else:
                assert (b[:, 2:] > b[:, :2]).all() and (b >= 0).all() and (b[:, 2] <= w).all() and (b[:, 3] <= h).all()


def test_our_iou_crop_draws_the_same_crops_as_torchvision():
    """IoUCrop is torchvision's RandomIoUCrop with faster checks: from the same random state it must give the same
    crop (or none) and the same boxes kept, for hands small and large, one to four per image."""
    from torchvision.transforms import v2

    kw = {"min_scale": 0.3, "min_aspect_ratio": 0.5 * 256 / 144, "max_aspect_ratio": 2.0 * 256 / 144}
    ours, theirs = IoUCrop(**kw), v2.RandomIoUCrop(**kw)
    gen = torch.Generator().manual_seed(0)
    img = tv_tensors.Image(torch.zeros(3, 144, 256, dtype=torch.uint8))
    crops = 0
    for i in range(120):
        n = int(torch.randint(1, 5, (1,), generator=gen))
        xy = torch.rand(n, 2, generator=gen) * torch.tensor([200.0, 100.0])
        wh = 8 + torch.rand(n, 2, generator=gen) * torch.tensor([120.0, 60.0])
        boxes = tv_tensors.BoundingBoxes(torch.cat([xy, (xy + wh).clamp(max=torch.tensor([256.0, 144.0]))], 1),
                                         format="XYXY", canvas_size=(144, 256))
        torch.manual_seed(i)
        want = theirs.make_params([img, boxes])
        after_theirs = torch.rand(1)
        torch.manual_seed(i)
        got = ours.make_params([img, boxes])
        assert torch.equal(torch.rand(1), after_theirs)  # the same number of draws
        assert got.keys() == want.keys()
        for k, v in want.items():
            assert torch.equal(got[k], v) if torch.is_tensor(v) else got[k] == v
        crops += bool(want)
    assert 40 < crops < 120  # both outcomes were exercised


# ------------------------------------------------------------------------------------------ bad input
def test_wrong_channels_rejected_wrong_size_resized():
    net = tiny_net().eval()
    with pytest.raises(ValueError, match="3 channels"):
        net.g(torch.rand(1, 1, 72, 128))
    with pytest.raises(ValueError, match="3 channels"):
        net(torch.rand(2, 4, 72, 128))
    with torch.no_grad():
        f = net.g(torch.rand(1, 3, 300, 400))
        assert tuple(f.shape[1:]) == net.feature_shape()
        det = net(torch.rand(1, 3, 300, 400))[0]
    assert len(det["boxes"]) and det["boxes"][:, 2].max() <= 400 and det["boxes"][:, 3].max() <= 300
    assert det["boxes"][:, 2].max() > 128  # reported in the input's pixels, not the network's


def test_bad_boxes_clipped_dropped_or_rejected(caplog):
    net = tiny_net()
    x = torch.rand(1, 3, 72, 128)
    t = [{"boxes": torch.tensor([[-10.0, 10.0, 40.0, 50.0], [30.0, 30.0, 30.0, 40.0], [200.0, 10.0, 220.0, 20.0]]),
          "labels": torch.tensor([1, 2, 3]), "video_id": "CARDS_X", "frame_num": 17}]
    with caplog.at_level(logging.WARNING):
        losses = net.loss(x, t)
    assert all(torch.isfinite(v) for v in losses.values())
    assert "video CARDS_X frame 17" in caplog.text and "dropped 2" in caplog.text
    bad = [{"boxes": torch.tensor([[float("nan"), 1.0, 5.0, 5.0]]), "labels": torch.tensor([1]),
            "video_id": "CARDS_X", "frame_num": 18}]
    with pytest.raises(ValueError, match="CARDS_X frame 18"):
        net.loss(x, bad)
    with pytest.raises(ValueError, match="labels must be 1..4"):
        net.loss(x, [{"boxes": torch.tensor([[1.0, 1.0, 9.0, 9.0]]), "labels": torch.tensor([7]), "image_id": "a"}])


def test_images_without_hands_train_as_negatives():
    x, _ = skin_blob_images(2)
    empty = [{"boxes": torch.zeros(0, 4), "labels": torch.zeros(0, dtype=torch.int64)}] * 2
    net = tiny_net(negatives_per_empty_image=16)
    losses = net.loss(x, empty)
    assert losses["bbox_regression"] == 0 and losses["classification"] > 0
    losses["classification"].backward()
    head_grad = sum(p.grad.abs().sum() for p in net.ssd.head.parameters() if p.grad is not None)
    assert head_grad > 0
    # torchvision's plain 3:1 rule (0 extra negatives) gives such a batch no loss at all
    assert tiny_net(negatives_per_empty_image=0).loss(x, empty)["classification"] == 0


# ------------------------------------------------------------------------------------------ learning
def test_loss_falls_and_tiny_preset_overfits_8_images():
    t0 = time.time()
    x, targets = skin_blob_images(8, empty_every=8)  # the last image has no hands
    net = tiny_net(negatives_per_empty_image=16)
    opt = torch.optim.AdamW(net.parameters(), lr=3e-3)
    first = None
    for _ in range(120):
        net.train()
        losses = net.loss(x, targets)
        loss = losses["bbox_regression"] + losses["classification"]
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.2 * first
    net.eval()
    with torch.no_grad():
        dets = net(x)
    recs = [frame_record(d, t, (128, 72)) for d, t in zip(dets, targets)]
    thr = choose_score_threshold(top_per_class(recs))
    f = evaluate(apply_threshold(recs, thr))["metrics"]["f_measure"]
    assert f["n"] == 2 and f["mean"] >= 90.0
    assert time.time() - t0 < 60


def _tiny_module_config(recon_weight: float) -> dict:
    """The tiny scale's ``model`` node of ``+experiment=hand_net`` as keyword arguments, with one epoch of each warm
    start phase."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    from ego_lightning.config import CONF_DIR

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["+experiment=hand_net", "scale=tiny"])
    mcfg = OmegaConf.to_container(cfg.model, resolve=True)
    mcfg.pop("_target_"), mcfg.pop("_convert_", None)
    mcfg["warm_start"] = {"bypass_epochs": 1, "recon_epochs": 1, "recon_weight": recon_weight}
    return mcfg


def test_warm_start_phases_train_the_parts_they_say():
    """bypass epochs leave the auto-encoder out; recon epochs train only the auto-encoder; then all train."""
    import torch

    from ego_lightning.modules.hand_net import HandNetModule

    mcfg = _tiny_module_config(1.0)

    m = HandNetModule(**mcfg)
    assert [m.training_phase(e) for e in range(3)] == ["bypass", "recon", "joint"]
    images = torch.rand(2, 3, 72, 128)
    targets = [{"boxes": torch.tensor([[10.0, 10.0, 40.0, 40.0]]), "labels": torch.tensor([2])} for _ in range(2)]
    ae = [p for n, p in m.named_parameters() if "autoencoder" in n]
    rest = [p for n, p in m.named_parameters() if "autoencoder" not in n]
    for epoch, ae_grads, rest_grads in ((0, False, True), (1, True, False), (2, True, True)):
        m.zero_grad(set_to_none=True)
        m.training_phase = lambda e=None, _ep=epoch: HandNetModule.training_phase(m, _ep)
        m.log = lambda *a, **k: None
        m.training_step((images, targets), 0).backward()
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in ae) == ae_grads, epoch
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in rest) == rest_grads, epoch
    assert m.net.body.bypass_autoencoder is False  # evaluation always runs the full f = h∘g


def test_image_reconstruction_trains_g_in_the_joint_phase_only_and_stays_out_of_f():
    """``image_recon_weight``: a training-only decoder from F to the image. Off by default (no decoder); on, its
    loss reaches g (trunk and encoder) in the joint phase and not before, and f = h∘g holds none of it."""
    import torch

    from ego_lightning.modules.hand_net import HandNetModule

    mcfg = _tiny_module_config(0.0)
    plain = HandNetModule(**mcfg)
    assert plain.image_decoder is None
    with pytest.raises(ValueError, match="image_recon_weight"):
        HandNetModule(**mcfg, image_recon_weight=-1.0)
    m = HandNetModule(**mcfg, image_recon_weight=1.0)
    assert set(m.net.state_dict()) == set(plain.net.state_dict())
    images = torch.rand(2, 3, 72, 128)
    targets = [{"boxes": torch.tensor([[10.0, 10.0, 40.0, 40.0]]), "labels": torch.tensor([2])} for _ in range(2)]
    logged = {}
    m.log = lambda name, value, **k: logged.__setitem__(name, float(value))
    for epoch, decoder_trains in ((0, False), (1, False), (2, True)):
        m.zero_grad(set_to_none=True)
        m.training_phase = lambda e=None, _ep=epoch: HandNetModule.training_phase(m, _ep)
        m.training_step((images, targets), 0).backward()
        assert any(p.grad is not None for p in m.image_decoder.parameters()) == decoder_trains, epoch
    assert logged["train/loss_image"] > 0
    # the joint phase's image loss alone reaches the trunk
    m.zero_grad(set_to_none=True)
    m.image_decoder.loss(m.net.g(images), m.net.normalized_input(images)).backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in m.net.backbone.trunk.parameters())


def test_trunk_weights_start_the_trunk_and_bad_files_are_clear_errors(tmp_path):
    """``model.backbone.trunk_weights`` starts the trunk from a file's ``trunk`` state (the object-pretrained g of
    ``scripts/pretrain_trunk_objects.py``); a missing file, a file without a trunk and a trunk of other layers are
    each an error naming the key."""
    torch.manual_seed(1)
    donor = narrow_vgg_backbone(CPU_BACKBONE["trunk_layers"]).trunk
    path = tmp_path / "trunk.pt"
    torch.save({"trunk": donor.state_dict()}, path)
    net = HandNet.from_config({**CPU_BACKBONE, "trunk_weights": str(path)}, CPU_AE, {}, (128, 72))
    for k, v in donor.state_dict().items():
        assert torch.equal(net.backbone.trunk.state_dict()[k], v), k
    plain = tiny_net()
    assert not torch.equal(plain.backbone.trunk[0].weight, donor[0].weight)

    with pytest.raises(FileNotFoundError, match="trunk_weights"):
        HandNet.from_config({**CPU_BACKBONE, "trunk_weights": str(tmp_path / "none.pt")}, CPU_AE, {}, (128, 72))
    torch.save({"state_dict": {}}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="no 'trunk'"):
        HandNet.from_config({**CPU_BACKBONE, "trunk_weights": str(tmp_path / "other.pt")}, CPU_AE, {}, (128, 72))
    wide = {**CPU_BACKBONE, "trunk_layers": [[16, 2], [32, 2], [32, 1], [64, 2], [128, 1]],
            "trunk_weights": str(path)}
    with pytest.raises(ValueError, match="its trunk does not fit this trunk"):
        HandNet.from_config(wide, CPU_AE, {}, (128, 72))


def test_frozen_pretrained_g_keeps_its_weights_and_statistics_through_lightning_fit(tmp_path):
    """``pretrained_lr_scale=0``: through the trainer's own loop, the parts of g that came from ``trunk_weights`` (here
    trunk and encoder) keep their weights and BatchNorm statistics while the rest learns; a fraction gives them that
    share of the rate; a scale without pretrained parts, or below 0, is a clear error."""
    import lightning as L
    from torch.utils.data import DataLoader

    from ego_lightning.modules.hand_net import HandNetModule

    mcfg = _tiny_module_config(1.0)
    mcfg["warm_start"] = {"bypass_epochs": 0, "recon_epochs": 0, "recon_weight": 0.0}
    mcfg["log_images"] = 0
    with pytest.raises(ValueError, match="needs a pretrained g"):
        HandNetModule(**mcfg, pretrained_lr_scale=0.0)
    donor = HandNetModule(**mcfg).net
    path = tmp_path / "g.pt"
    torch.save({"trunk": donor.backbone.trunk.state_dict(), "encoder": donor.autoencoder.encoder.state_dict()}, path)
    mcfg["backbone"] = {**mcfg["backbone"], "trunk_weights": str(path)}
    with pytest.raises(ValueError, match="pretrained_lr_scale"):
        HandNetModule(**mcfg, pretrained_lr_scale=-1)

    x, targets = skin_blob_images(4)
    loader = DataLoader([(x[i:i + 2], targets[i:i + 2]) for i in (0, 2)], batch_size=None)
    m = HandNetModule(**mcfg, pretrained_lr_scale=0.0)
    assert len(m.net.pretrained_parts) == 2
    before = {k: v.clone() for k, v in m.net.state_dict().items()}
    trainer = L.Trainer(max_epochs=2, accelerator="cpu", logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0)
    trainer.fit(m, loader, loader)
    after = m.net.state_dict()
    frozen = [k for k in after if ".trunk." in k or ".autoencoder.encoder." in k]
    assert frozen and all(torch.equal(after[k], before[k]) for k in frozen)
    assert any(not torch.equal(after[k], before[k]) for k in after if "decoder" in k)
    assert "trunk_weights" not in m.net.config["backbone"]  # the checkpoint holds the weights, not the file's path

    half = HandNetModule(**mcfg, pretrained_lr_scale=0.5)
    trainer = L.Trainer(max_steps=1, accelerator="cpu", logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0)
    trainer.fit(half, loader)
    rest_lr, pretrained_lr = (g["lr"] for g in trainer.optimizers[0].param_groups)
    assert pretrained_lr == pytest.approx(0.5 * rest_lr)


def test_pretraining_script_writes_a_g_the_hand_network_starts_from(tmp_path):
    """``scripts/pretrain_trunk_objects.py --encoder`` on a few rendered frames writes a file whose trunk and encoder
    the hand network of the same presets loads as they are (the real path from the script to ``trunk_weights``)."""
    import subprocess
    import sys

    from omegaconf import OmegaConf

    from ego_lightning.config import CONF_DIR

    out = tmp_path / "g.pt"
    ae_yaml = CONF_DIR / "model" / "autoencoder" / "cpu.yaml"
    res = subprocess.run([sys.executable, "scripts/pretrain_trunk_objects.py", "--out", str(out), "--clips", "2",
                          "--per-clip", "2", "--val-clips", "1", "--epochs", "1", "--image-size", "128", "72",
                          "--encoder", str(ae_yaml)],
                         capture_output=True, text=True, cwd=CONF_DIR.parent,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert res.returncode == 0, res.stderr[-2000:]
    assert "held-out peak error" in res.stdout
    saved = torch.load(out, weights_only=True)
    bb = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "model" / "backbone" / "cpu.yaml"))
    ae = OmegaConf.to_container(OmegaConf.load(ae_yaml))
    net = HandNet.from_config({**bb, "trunk_weights": str(out)}, ae, {}, (128, 72))
    assert len(net.pretrained_parts) == 2
    for k, v in saved["trunk"].items():
        assert torch.equal(net.backbone.trunk.state_dict()[k], v), k
    for k, v in saved["encoder"].items():
        assert torch.equal(net.autoencoder.encoder.state_dict()[k], v), k
