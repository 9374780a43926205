"""The hand representation network f = h ∘ g (paper §III-B, SPEC §4): SSD with a conv auto-encoder inside.

    g : images [B, 3, H, W] in [0, 1]  →  F [B, C_F, H_F, W_F]          (trunk, then the encoder)
    h : F, image size (W, H)           →  per image {"boxes", "scores", "labels"}
                                          (decoder, SSD source layers, heads, default boxes, decoding, NMS)

The SSD parts are torchvision's: the model is a ``torchvision.models.detection.SSD`` whose backbone is
trunk → encoder → decoder → source layers, so its box coder (weights 10, 10, 5, 5), ``SSDMatcher`` (IoU 0.5
plus each ground truth's best prior), multibox loss (smooth L1 + cross-entropy, 3:1 hard negatives) and
post-processing (score > 0.01, top 400 per class, per-class NMS at 0.45, 200 detections) are used as they are.
``HandNet.ssd(list_of_images)`` is that plain torchvision forward; :meth:`HandNet.g` and :meth:`HandNet.h` run the
same modules in two halves, so ``h(g(x))`` gives exactly its boxes.

One addition to torchvision's loss, ``negatives_per_empty_image`` (default 0 = torchvision): SSD's hard-negative
count is 3 × the image's positives, so an image without hands adds nothing to the loss; with k > 0 its k hardest
background priors are added to the classification loss (same normalisation by the batch's positives).

Labels: 0 background, ``i + 1`` = ``HAND_CLASSES[i]``. Boxes: xyxy pixels.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchvision.models.detection.ssd import SSD
from torchvision.ops import box_iou, clip_boxes_to_image

from ego_lightning.classes import HAND_CLASSES
from ego_lightning.models.anchors import HandDefaultBoxes
from ego_lightning.models.autoencoder import ConvAutoEncoder
from ego_lightning.models.backbones import Backbone, build_backbone

log = logging.getLogger(__name__)

NUM_CLASSES = len(HAND_CLASSES) + 1  # + background
MIN_BOX_SIDE = 1.0  # pixels: after clipping, a ground-truth box narrower or lower than this is dropped


def load_pretrained_g(path: str | Path, parts: dict[str, nn.Module]) -> list[str]:
    """Load a pretrained g from ``path``: a checkpoint of the ``pretrain_g`` stage (its ``trunk.*`` and
    ``encoder.*`` weights), or a torch file of ``{"trunk": state_dict, "encoder": state_dict (optional)}``
    (``scripts/pretrain_trunk_objects.py``). ``parts`` maps those names to the modules; each state the file holds
    must fit its module exactly. Returns the names loaded; a clear error otherwise."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise FileNotFoundError(f"model.backbone.trunk_weights: {p} does not exist")
    try:
        state = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the user's input error
        raise ValueError(f"model.backbone.trunk_weights: {p} is not a torch file ({e})") from e
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict) and "ego_lightning" in state:  # a run's
        stage = dict(state["ego_lightning"]).get("stage")
        if stage != "scene_pretrain":
            raise ValueError(f"model.backbone.trunk_weights: {p} is a checkpoint of stage {stage!r}; g's initial "
                             "weights come from `python -m ego_lightning.train +experiment=pretrain_g` "
                             "(stage 'scene_pretrain')")
        sd = state["state_dict"]
        state = {name: {k[len(name) + 1:]: v for k, v in sd.items() if k.startswith(name + ".")}
                 for name in ("trunk", "encoder")}
        state = {k: v for k, v in state.items() if v}
    if not isinstance(state, dict) or not isinstance(state.get("trunk"), dict):
        raise ValueError(f"model.backbone.trunk_weights: {p} holds no 'trunk' state dict")
    loaded = []
    for name, module in parts.items():
        if name not in state:
            continue
        try:
            module.load_state_dict(state[name], strict=True)
        except RuntimeError as e:
            raise ValueError(f"model.backbone.trunk_weights: {p}: its {name} does not fit this {name} "
                             f"(model.backbone / model.autoencoder; for +experiment=hand_net_pg give the pretraining "
                             f"the same presets: pipeline.upstream.pretrained_g.overrides=[...]): "
                             f"{str(e).splitlines()[0]}") from e
        loaded.append(name)
    log.info("g: initial weights of %s from %s", " and ".join(loaded), p)
    return loaded


class HandFeatureBody(nn.Module):
    """The backbone torchvision's SSD sees: normalised image → OrderedDict of source maps.

    ``trunk`` → ``autoencoder.encode`` (F) → ``autoencoder.decode`` → ``sources``.
    """

    def __init__(self, backbone: Backbone, autoencoder: ConvAutoEncoder):
        super().__init__()
        if autoencoder.in_channels != backbone.out_channels:
            raise ValueError(
                f"auto-encoder in_channels {autoencoder.in_channels} != trunk channels {backbone.out_channels}"
            )
        self.backbone = backbone
        self.autoencoder = autoencoder
        self.out_channels = list(backbone.source_channels)
        # Warm start only (HandNetModule.warm_start): trunk → sources directly, the auto-encoder left out.
        self.bypass_autoencoder = False

    def forward(self, x: Tensor) -> OrderedDict[str, Tensor]:
        t = self.backbone.trunk(x)
        if self.bypass_autoencoder:
            return self.backbone.sources(t)
        return self.backbone.sources(self.autoencoder.decode(self.autoencoder.encode(t), t.shape[-2:]))


class ImageDecoder(nn.Module):
    """A training-only head: F ``[B, C_F, H_F, W_F]`` → the image ``[B, 3, 4·H_F, 4·W_F]`` (two 3×3 convs, each after
    a ×2 upsampling, then a 3×3 conv to RGB). Its loss asks g to keep the whole scene in F; measured, F then keeps the
    table and the partner, and places the trivet no better (docs/figures.md, "The push is in the world, not in F")."""

    def __init__(self, feature_channels: int, hidden: int = 32):
        super().__init__()
        self.layers = nn.Sequential(
            nn.Conv2d(feature_channels, hidden, 3, padding=1), nn.ReLU(inplace=True),
            nn.Upsample(scale_factor=2, mode="nearest"), nn.Conv2d(hidden, hidden, 3, padding=1), nn.ReLU(inplace=True),
            nn.Upsample(scale_factor=2, mode="nearest"), nn.Conv2d(hidden, 3, 3, padding=1),
        )

    def forward(self, features: Tensor) -> Tensor:
        return self.layers(features)

    def loss(self, features: Tensor, image: Tensor) -> Tensor:
        """Mean squared error against ``image`` ``[B, 3, H, W]`` (g's normalised input) averaged down to the output's
        size."""
        pred = self(features)
        return F.mse_loss(pred, F.adaptive_avg_pool2d(image, pred.shape[-2:]))


class _HandSSD(SSD):
    """torchvision's SSD, whose loss optionally mines negatives in images without any positive prior."""

    def __init__(self, *args, negatives_per_empty_image: int = 0, **kwargs):
        super().__init__(*args, **kwargs)
        self.negatives_per_empty_image = int(negatives_per_empty_image)

    def compute_loss(self, targets, head_outputs, anchors, matched_idxs) -> dict[str, Tensor]:
        losses = super().compute_loss(targets, head_outputs, anchors, matched_idxs)
        k = self.negatives_per_empty_image
        empty = [i for i, m in enumerate(matched_idxs) if not bool((m >= 0).any())]
        if k > 0 and empty:
            logits = head_outputs["cls_logits"][empty]  # [E, A, C]
            e, a, c = logits.shape
            bg = torch.zeros(e * a, dtype=torch.int64, device=logits.device)
            ce = F.cross_entropy(logits.reshape(-1, c), bg, reduction="none").view(e, a)
            hard = ce.topk(min(k, a), dim=1).values.sum()
            n_fg = max(1, sum(int((m >= 0).sum()) for m in matched_idxs))
            losses["classification"] = losses["classification"] + hard / n_fg
        return losses


def sanitize_targets(targets: Sequence[Mapping[str, Any]], image_size: Sequence[int]) -> list[dict[str, Tensor]]:
    """Check and clean ground truth for images of ``image_size`` (W, H).

    Boxes (``[N, 4]`` xyxy pixels) are clipped to the image; a box whose clipped width or height is under
    1 px (degenerate, or outside the image) is dropped with a warning naming the frame (``image_id``).
    Non-finite boxes, a wrong shape or labels outside 1..4 raise ``ValueError`` naming the frame.
    Returns ``[{"boxes": FloatTensor[M, 4], "labels": LongTensor[M]}]``; M may be 0 (all-negative image).
    """
    w, h = int(image_size[0]), int(image_size[1])
    out = []
    for i, t in enumerate(targets):
        where = _frame_name(t, i)
        boxes = torch.as_tensor(t["boxes"]).float()
        labels = torch.as_tensor(t["labels"]).long().reshape(-1)
        if boxes.numel() == 0:
            boxes = boxes.reshape(0, 4)
        if boxes.dim() != 2 or boxes.shape[1] != 4 or boxes.shape[0] != labels.shape[0]:
            raise ValueError(f"{where}: boxes must be [N, 4] with N labels, "
                             f"got {tuple(boxes.shape)} and {labels.shape[0]}")
        if not torch.isfinite(boxes).all():
            raise ValueError(f"{where}: boxes hold NaN or inf: {boxes.tolist()}")
        if labels.numel() and (labels.min() < 1 or labels.max() > len(HAND_CLASSES)):
            raise ValueError(f"{where}: labels must be 1..{len(HAND_CLASSES)} (HAND_CLASSES order), "
                             f"got {labels.tolist()}")
        clipped = clip_boxes_to_image(boxes, (h, w))
        ok = ((clipped[:, 2] - clipped[:, 0]) >= MIN_BOX_SIDE) & ((clipped[:, 3] - clipped[:, 1]) >= MIN_BOX_SIDE)
        if not bool(ok.all()):
            log.warning(
                "%s: dropped %d degenerate or out-of-image box(es) %s (image %dx%d)",
                where, int((~ok).sum()), boxes[~ok].tolist(), w, h,
            )
        out.append({"boxes": clipped[ok], "labels": labels[ok]})
    return out


def _frame_name(t: Mapping[str, Any], i: int) -> str:
    if "video_id" in t and "frame_num" in t:
        return f"video {t['video_id']} frame {t['frame_num']}"
    if "image_id" in t:
        return f"image {t['image_id']}"
    return f"batch item {i}"


class HandNet(nn.Module):
    """f = h ∘ g; see the module docstring.

    Args:
        backbone: trunk + SSD source layers (:mod:`ego_lightning.models.backbones`).
        autoencoder: :class:`ConvAutoEncoder` with ``in_channels == backbone.out_channels``.
        anchors: :class:`HandDefaultBoxes` with one aspect-ratio list per source map.
        image_size: (W, H) the network is trained at; inputs of another size are resized to it.
        negatives_per_empty_image: see the module docstring.
        The rest are torchvision ``SSD`` arguments (``neg_pos_ratio`` = 3 gives SSD's 3:1).
    """

    def __init__(
        self,
        backbone: Backbone,
        autoencoder: ConvAutoEncoder,
        anchors: HandDefaultBoxes,
        image_size: Sequence[int] = (256, 144),
        score_thresh: float = 0.01,
        nms_thresh: float = 0.45,
        detections_per_img: int = 200,
        topk_candidates: int = 400,
        iou_thresh: float = 0.5,
        neg_pos_ratio: float = 3.0,
        negatives_per_empty_image: int = 0,
    ):
        super().__init__()
        if len(anchors.aspect_ratios) != len(backbone.source_channels):
            raise ValueError(
                f"model.backbone.default_boxes.aspect_ratios has {len(anchors.aspect_ratios)} entries "
                "but the backbone gives "
                f"{len(backbone.source_channels)} source maps; give one list per map"
            )
        self._size = (int(image_size[0]), int(image_size[1]))
        self.pretrained_parts: list[nn.Module] = []  # the parts of g loaded pretrained (from_config's trunk_weights)
        self.ssd = _HandSSD(
            HandFeatureBody(backbone, autoencoder),
            anchors,
            self._size,
            NUM_CLASSES,
            image_mean=backbone.image_mean,
            image_std=backbone.image_std,
            score_thresh=score_thresh,
            nms_thresh=nms_thresh,
            detections_per_img=detections_per_img,
            iou_thresh=iou_thresh,
            topk_candidates=topk_candidates,
            positive_fraction=1.0 / (1.0 + float(neg_pos_ratio)),
            negatives_per_empty_image=negatives_per_empty_image,
        )
        self.register_buffer("_mean", torch.tensor(backbone.image_mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor(backbone.image_std).view(1, 3, 1, 1), persistent=False)
        self._warned_resize = False

    # ------------------------------------------------------------------------------------------ building
    @classmethod
    def from_config(
        cls,
        backbone: Mapping[str, Any],
        autoencoder: Mapping[str, Any],
        detector: Mapping[str, Any] | None,
        image_size: Sequence[int],
    ) -> HandNet:
        """Build from the ``model/backbone`` and ``model/autoencoder`` config nodes and ``model.detector``.

        ``backbone``: ``name`` (``vgg16`` | ``narrow_vgg``), that builder's keys, and ``default_boxes``
        (``aspect_ratios`` — one list per source map —, ``min_ratio`` / ``max_ratio`` or ``scales``,
        ``square_pixels``), which belong to the backbone because they follow its source maps.
        ``autoencoder``: :class:`ConvAutoEncoder` keys. ``detector``: the remaining :class:`HandNet` keys
        (``nms_thresh``, ``negatives_per_empty_image``, ...). A ``preset`` key (a label) is ignored.
        """
        # trunk_weights is where g started; the state dict holds the weights, so a checkpoint needs no other file
        config = {"backbone": {k: v for k, v in dict(backbone).items() if k != "trunk_weights"},
                  "autoencoder": dict(autoencoder), "detector": dict(detector or {}),
                  "image_size": [int(v) for v in image_size]}
        bb = {k: v for k, v in dict(backbone).items() if k != "preset"}
        if "name" not in bb:
            raise ValueError("model.backbone.name is missing (vgg16 or narrow_vgg)")
        name = bb.pop("name")
        boxes = dict(bb.pop("default_boxes", None) or {})
        trunk_weights = bb.pop("trunk_weights", None)
        back = build_backbone(name, **bb)
        ae = ConvAutoEncoder(back.out_channels, **{k: v for k, v in dict(autoencoder).items() if k != "preset"})
        pretrained = (load_pretrained_g(trunk_weights, {"trunk": back.trunk, "encoder": ae.encoder})
                      if trunk_weights else [])
        if "aspect_ratios" not in boxes:
            raise ValueError("model.backbone.default_boxes.aspect_ratios is missing (one list per source map)")
        anchors = HandDefaultBoxes(
            boxes.pop("aspect_ratios"),
            min_ratio=boxes.pop("min_ratio", 0.15),
            max_ratio=boxes.pop("max_ratio", 0.9),
            scales=boxes.pop("scales", None),
            square_pixels=boxes.pop("square_pixels", True),
        )
        if boxes:
            raise ValueError(f"model.backbone.default_boxes: unknown keys {sorted(boxes)}")
        net = cls(back, ae, anchors, image_size, **dict(detector or {}))
        net.pretrained_parts = [back.trunk if n == "trunk" else ae.encoder for n in pretrained]
        net.config = config  # what rebuilds it (stored by the regressor, whose checkpoint then needs no other file)
        return net

    # ------------------------------------------------------------------------------------------ parts
    @property
    def image_size(self) -> tuple[int, int]:
        """(W, H) of the network input."""
        return self._size

    @property
    def body(self) -> HandFeatureBody:
        return self.ssd.backbone

    @property
    def backbone(self) -> Backbone:
        return self.ssd.backbone.backbone

    @property
    def autoencoder(self) -> ConvAutoEncoder:
        return self.ssd.backbone.autoencoder

    def feature_shape(self, image_size: Sequence[int] | None = None) -> tuple[int, int, int]:
        """(C_F, H_F, W_F) of F for an input of ``image_size`` (W, H), default the network's."""
        w, h = image_size or self._size
        ht, wt = self.backbone.trunk_size((h, w))
        return self.autoencoder.bottleneck_channels, (ht + 1) // 2, (wt + 1) // 2

    def num_default_boxes(self, image_size: Sequence[int] | None = None) -> int:
        """Number of default boxes (priors) for an input of ``image_size`` (W, H)."""
        w, h = image_size or self._size
        return int(self._default_boxes((h, w), self._grid_sizes((h, w)), 1)[0].shape[0])

    # ------------------------------------------------------------------------------------------ g and h
    def g(self, images: Tensor) -> Tensor:
        """Feature extractor: images ``[B, 3, H, W]`` (float in [0, 1], or uint8) → F ``[B, C_F, H_F, W_F]``.

        Images of another size than :attr:`image_size` are resized to it (bilinear); other channel counts are
        rejected with ``ValueError``. F is the encoder's (ReLU) output at 1/(2·trunk stride) of the input.
        """
        x, _ = self._prepare(images)
        return self.autoencoder.encode(self.backbone.trunk(self._normalize(x)))

    def h(self, features: Tensor, image_size: Sequence[int] | None = None) -> list[dict[str, Tensor]]:
        """Box estimator: F ``[B, C_F, H_F, W_F]`` → per image ``{"boxes": [N, 4] xyxy pixels, "scores": [N],
        "labels": [N] in 1..4}`` (after torchvision's post-processing), for images of ``image_size`` (W, H)
        (default: :attr:`image_size`, the plane g worked in). Default boxes are made for that size."""
        head_outputs, anchors, hw = self.h_raw(features, image_size)
        return self.ssd.postprocess_detections(head_outputs, anchors, [hw] * features.shape[0])

    def h_raw(self, features: Tensor, image_size: Sequence[int] | None = None):
        """h without post-processing: ``(head_outputs, default_boxes, (H, W))`` where ``head_outputs`` =
        ``{"bbox_regression": [B, A, 4], "cls_logits": [B, A, 5]}`` and ``default_boxes`` = ``[B] × [A, 4]``."""
        w, h = image_size or self._size
        head_outputs, feats = self._head(features, (int(h), int(w)))
        anchors = self._default_boxes((int(h), int(w)), [f.shape[-2:] for f in feats], features.shape[0], feats[0])
        return head_outputs, anchors, (int(h), int(w))

    @torch.no_grad()
    def top_per_class(self, features: Tensor, image_size: Sequence[int] | None = None
                      ) -> list[dict[str, tuple[list[float], float]]]:
        """The top-scoring box of each hand class, per map: ``[{class name: (xyxy box in pixels of image_size,
        score)}]`` (classes whose best score is not above the post-processing's ``score_thresh`` omitted). It is the
        first box of that class in :meth:`h`'s output (non-maximum suppression never removes a class's best box),
        found with one argmax per class and four box decodes instead of decoding every default box and running NMS:
        the robot's perception needs only that box."""
        head, anchors, hw = self.h_raw(features, image_size)
        scores = head["cls_logits"].softmax(-1)[..., 1:]  # [B, A, classes]
        best, idx = scores.max(1)  # [B, classes]
        out = []
        for b in range(features.shape[0]):
            boxes = self.ssd.box_coder.decode_single(head["bbox_regression"][b, idx[b]], anchors[b][idx[b]])
            boxes = clip_boxes_to_image(boxes, hw).tolist()
            out.append({name: (boxes[c], float(best[b, c])) for c, name in enumerate(HAND_CLASSES)
                        if float(best[b, c]) > self.ssd.score_thresh})
        return out

    def h_modules(self) -> list[nn.Module]:
        """The modules h runs on F (the auto-encoder's decoder, the source layers, the SSD head): what a future head
        (:class:`~ego_lightning.models.future.FutureHandPredictor`) trains."""
        ae = self.autoencoder
        return [ae.up, ae.up_act, ae.decoder, self.backbone.sources, self.ssd.head]

    def head_outputs(self, features: Tensor) -> dict[str, Tensor]:
        """h's raw outputs in the network's plane, without default boxes or post-processing: F ``[B, C_F, H_F, W_F]``
        → ``{"bbox_regression": [B, A, 4], "cls_logits": [B, A, 5]}``."""
        w, h = self._size
        return self._head(features, (int(h), int(w)))[0]

    def _head(self, features: Tensor, hw: tuple[int, int]) -> tuple[dict[str, Tensor], list[Tensor]]:
        feats = list(self._sources(features, hw).values())
        return self.ssd.head(feats), feats

    def forward(self, images: Tensor) -> list[dict[str, Tensor]]:
        """f(images) = h(g(images)): detections per image, boxes in pixels of the images as given."""
        x, scale = self._prepare(images)
        dets = self.h(self.autoencoder.encode(self.backbone.trunk(self._normalize(x))))
        return self._rescale(dets, scale)

    # ------------------------------------------------------------------------------------------ loss
    def reconstruction_loss(self, images: Tensor) -> Tensor:
        """The auto-encoder's reconstruction error of the trunk map, ``‖decode(encode(t)) − t‖² / ‖t‖²`` (means
        over elements), with the trunk map ``t`` of ``images [B, 3, H, W]`` held fixed (no gradient to the trunk)."""
        x, _ = self._prepare(images)
        with torch.no_grad():
            t = self.backbone.trunk(self._normalize(x))
        rec = self.autoencoder(t)
        return F.mse_loss(rec, t) / (t.pow(2).mean() + 1e-6)

    def loss(self, images: Tensor, targets: Sequence[Mapping[str, Any]]) -> dict[str, Tensor]:
        """SSD multibox loss ``{"bbox_regression", "classification"}`` (each normalised by the positives).

        ``targets``: per image ``{"boxes": [N, 4] xyxy pixels of that image, "labels": [N] in 1..4}``; N may be
        0. Boxes are clipped / checked by :func:`sanitize_targets`; resized images carry their boxes along.
        """
        losses, _ = self._run(images, targets, detect=False)
        return losses

    def loss_and_detections(self, images: Tensor, targets: Sequence[Mapping[str, Any]]):
        """One pass giving both the loss (as :meth:`loss`) and the detections (as :meth:`forward`)."""
        return self._run(images, targets, detect=True)

    def _run(self, images, targets, detect: bool):
        x, scale = self._prepare(images)
        if len(targets) != x.shape[0]:
            raise ValueError(f"{x.shape[0]} images but {len(targets)} targets")
        targets = self._scale_targets(targets, scale)
        clean = sanitize_targets(targets, self._size)
        t = self.backbone.trunk(self._normalize(x))
        # warm start: with the auto-encoder bypassed, the trunk map goes to the source layers as it is
        head_outputs, anchors, hw = self.h_raw(t if self.body.bypass_autoencoder else self.autoencoder.encode(t))
        matched = []
        for a, t in zip(anchors, clean):
            t["boxes"], t["labels"] = t["boxes"].to(a), t["labels"].to(a.device)
            if t["boxes"].numel() == 0:
                matched.append(torch.full((a.shape[0],), -1, dtype=torch.int64, device=a.device))
            else:
                matched.append(self.ssd.proposal_matcher(box_iou(t["boxes"], a)))
        losses = self.ssd.compute_loss(clean, head_outputs, anchors, matched)
        dets = None
        if detect:
            with torch.no_grad():
                dets = self._rescale(self.ssd.postprocess_detections(head_outputs, anchors, [hw] * x.shape[0]), scale)
        return losses, dets

    def normalized_input(self, images: Tensor) -> Tensor:
        """What g's trunk reads: ``images`` ``[B, 3, H, W]`` resized to :attr:`image_size` and normalised."""
        x, _ = self._prepare(images)
        return self._normalize(x)

    # ------------------------------------------------------------------------------------------ helpers
    def _normalize(self, x: Tensor) -> Tensor:
        return (x - self._mean) / self._std

    def _sources(self, features: Tensor, hw: tuple[int, int]):
        if features.dim() != 4:
            raise ValueError(f"F must be [B, C_F, H_F, W_F], got shape {tuple(features.shape)}")
        if self.body.bypass_autoencoder:  # warm start only: ``features`` is the trunk map
            return self.backbone.sources(features)
        trunk_hw = self.backbone.trunk_size(hw)
        return self.backbone.sources(self.autoencoder.decode(features, trunk_hw))

    def _grid_sizes(self, hw: tuple[int, int]) -> list[tuple[int, int]]:
        c, fh, fw = self.feature_shape((hw[1], hw[0]))
        dev = next(self.parameters()).device
        with torch.no_grad():
            feats = self._sources(torch.zeros(1, c, fh, fw, device=dev), hw)
        return [tuple(f.shape[-2:]) for f in feats.values()]

    def _default_boxes(self, hw, grid_sizes, batch: int, like: Tensor | None = None) -> list[Tensor]:
        """``[batch]`` × the default boxes of one image (the same tensor: they depend on the sizes only, so they are
        made once per size, device and dtype)."""
        kw = {"device": like.device, "dtype": like.dtype} if like is not None else {}
        key = (tuple(int(v) for v in hw), tuple(tuple(int(v) for v in g) for g in grid_sizes), str(kw))
        cache = self.__dict__.setdefault("_anchor_cache", {})
        if key not in cache:
            cache[key] = self.ssd.anchor_generator.for_size(hw, grid_sizes, 1, **kw)[0]
        return [cache[key]] * int(batch)

    def _prepare(self, images: Tensor) -> tuple[Tensor, tuple[float, float] | None]:
        """Validate, convert to float [0, 1] and resize to :attr:`image_size`. Returns the batch and the
        (sx, sy) factors from network pixels back to the input's (None when not resized)."""
        if not isinstance(images, Tensor):
            raise TypeError(f"images must be a Tensor [B, 3, H, W], got {type(images).__name__}")
        if images.dim() == 3:
            images = images.unsqueeze(0)
        if images.dim() != 4 or images.shape[1] != 3:
            raise ValueError(
                f"images must be RGB [B, 3, H, W], got shape {tuple(images.shape)}; grayscale or RGBA input is "
                "rejected: convert it to 3 channels first"
            )
        if images.dtype == torch.uint8:
            images = images.float() / 255.0
        elif not images.is_floating_point():
            raise ValueError(f"images must be float in [0, 1] or uint8, got dtype {images.dtype}")
        h, w = images.shape[-2:]
        if (w, h) == self._size:
            return images, None
        if not self._warned_resize:
            log.warning("HandNet: input %dx%d resized to the network's %dx%d (W x H)", w, h, *self._size)
            self._warned_resize = True
        x = F.interpolate(images, size=(self._size[1], self._size[0]), mode="bilinear", align_corners=False,
                          antialias=w > self._size[0] or h > self._size[1])
        return x, (w / self._size[0], h / self._size[1])

    def _scale_targets(self, targets, scale):
        if scale is None:
            return list(targets)
        s = torch.tensor([1 / scale[0], 1 / scale[1], 1 / scale[0], 1 / scale[1]])
        return [{**t, "boxes": torch.as_tensor(t["boxes"]).float().reshape(-1, 4) * s} for t in targets]

    @staticmethod
    def _rescale(dets, scale):
        if scale is None or dets is None:
            return dets
        s = torch.tensor([scale[0], scale[1], scale[0], scale[1]])
        return [{**d, "boxes": d["boxes"] * s.to(d["boxes"])} for d in dets]


def fold_batch_norm(module: nn.Module) -> int:
    """Fold every eval-mode BatchNorm2d that directly follows a conv into the conv's weights, in place, for inference
    (torch's ``fuse_conv_bn_eval``; the same outputs within float rounding, one op less per layer): consecutive
    ``Conv2d`` / ``ConvTranspose2d`` then ``BatchNorm2d`` children of a ``Sequential``, the ``layer`` / ``norm``
    pairs of the auto-encoder's residual blocks and its ``up`` / ``up_act``. The BatchNorm becomes ``Identity``.
    Returns the number folded; refuses a module in training mode (its statistics would be frozen into the weights)."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    if module.training:
        raise RuntimeError("fold_batch_norm: the module is in training mode (call .eval() first)")
    convs = (nn.Conv2d, nn.ConvTranspose2d)
    folded = 0

    def fuse(conv, bn):
        return fuse_conv_bn_eval(conv, bn, transpose=isinstance(conv, nn.ConvTranspose2d))

    for m in module.modules():
        if isinstance(m, nn.Sequential):
            names = list(m._modules)
            for a, b in zip(names, names[1:]):
                if isinstance(m._modules[a], convs) and isinstance(m._modules[b], nn.BatchNorm2d):
                    m._modules[a], m._modules[b] = fuse(m._modules[a], m._modules[b]), nn.Identity()
                    folded += 1
        elif isinstance(getattr(m, "layer", None), convs) and isinstance(getattr(m, "norm", None), nn.BatchNorm2d):
            m.layer, m.norm = fuse(m.layer, m.norm), nn.Identity()
            folded += 1
        elif (isinstance(getattr(m, "up", None), convs) and isinstance(getattr(m, "up_act", None), nn.Sequential)
              and isinstance(m.up_act[0], nn.BatchNorm2d)):  # the auto-encoder's upsampling: up_act(up(x))
            m.up, m.up_act[0] = fuse(m.up, m.up_act[0]), nn.Identity()
            folded += 1
    return folded


def parameter_count(module: nn.Module) -> int:
    return int(sum(p.numel() for p in module.parameters()))


__all__ = ["HandNet", "HandFeatureBody", "sanitize_targets", "NUM_CLASSES", "fold_batch_norm", "parameter_count"]
