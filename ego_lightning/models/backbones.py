"""Backbones of the hand network: a *trunk* (image → feature map, part of g) and the SSD *source layers*
(decoder output → the multi-scale maps the SSD heads read, part of h).

Two kinds, chosen by ``model/backbone`` (``name``):

* ``vgg16`` (the ``paper`` preset): torchvision's ``vgg16`` cut at relu4_3 (stride 8, 512 channels) as the
  trunk; the SSD300 layers that follow conv4_3 in torchvision's own SSD (pool4, conv5_x, dilated fc6, fc7,
  conv8_2 … conv11_2, all built by ``torchvision.models.detection.ssd.SSDFeatureExtractorVGG``) as source layers,
  with SSD's L2Norm (scale 20) on the first source. ImageNet weights are loaded when a torchvision weight file is
  on disk (``weights_path``, else the torch hub cache); otherwise the trunk starts from random weights and the
  log says so. Nothing is downloaded.
* ``narrow_vgg`` (the ``cpu`` preset): a narrow VGG-style trunk (3×3 conv + BatchNorm + ReLU, strided convs
  in place of pooling) to stride 8, and ``num_extra`` stride-2 blocks (1×1 reduce, 3×3 stride 2) as sources.

Shapes: trunk ``[B, 3, H, W] → [B, C_t, H_t, W_t]`` (``C_t = out_channels``, ``H_t, W_t`` from
:func:`spatial_output_size`); source layers ``[B, C_t, H_t, W_t] → list of [B, C_k, H_k, W_k]`` with
``C_k = source_channels[k]``, the first at the trunk's stride.
"""

from __future__ import annotations

import logging
import os
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models import vgg16
from torchvision.models.detection.ssd import SSDFeatureExtractorVGG

log = logging.getLogger(__name__)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
VGG16_IMAGENET_FILE = "vgg16-397923af.pth"
"""File name of torchvision's ``VGG16_Weights.IMAGENET1K_V1`` in the torch hub cache."""

RELU4_3 = 23
"""``vgg16().features[:23]`` ends with relu4_3 (conv4_3 is index 21)."""


def spatial_output_size(trunk: nn.Module, size_hw: Sequence[int]) -> tuple[int, int]:
    """(H_t, W_t) the chain-structured ``trunk`` produces from an (H, W) input, without running it.

    Applies the Conv2d / MaxPool2d size formula to every such layer in registration order, which is the order
    they run in for both trunks here (``nn.Sequential`` of conv, norm, ReLU and pool layers).
    """
    h, w = int(size_hw[0]), int(size_hw[1])
    for m in trunk.modules():
        if isinstance(m, (nn.Conv2d, nn.MaxPool2d)):
            k, s, p, d = (_pair(getattr(m, a)) for a in ("kernel_size", "stride", "padding", "dilation"))
            ceil = bool(getattr(m, "ceil_mode", False))
            h, w = (_conv_len(n, k[i], s[i], p[i], d[i], ceil) for i, n in enumerate((h, w)))
            if h < 1 or w < 1:
                raise ValueError(f"input {tuple(size_hw)} (H, W) is too small for the trunk: a layer output is {h}x{w}")
    return h, w


def _pair(v) -> tuple[int, int]:
    return (int(v[0]), int(v[1])) if isinstance(v, (tuple, list)) else (int(v), int(v))


def _conv_len(n: int, k: int, s: int, p: int, d: int, ceil: bool) -> int:
    span = n + 2 * p - d * (k - 1) - 1
    out = -(-span // s) + 1 if ceil else span // s + 1
    if ceil and (out - 1) * s >= n + p:  # PyTorch: the last pooling window must start inside the input
        out -= 1
    return out


class L2Norm(nn.Module):
    """SSD's channel-wise L2 normalisation with a learned per-channel scale (initial value ``scale``)."""

    def __init__(self, channels: int, scale: float = 20.0):
        super().__init__()
        self.weight = nn.Parameter(torch.full((channels,), float(scale)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.weight.view(1, -1, 1, 1) * F.normalize(x)


class SourceLayers(nn.Module):
    """Decoder output ``[B, C_t, H_t, W_t]`` → ``OrderedDict`` of SSD source maps ``"0" … "K-1"``.

    Source 0 is the decoder output itself (through ``first`` (L2Norm or identity)); source k > 0 is
    ``extras[k-1]`` applied to source k-1's input chain, as in SSD.
    """

    def __init__(self, first: nn.Module, extras: nn.ModuleList, source_channels: Sequence[int]):
        super().__init__()
        self.first = first
        self.extras = extras
        self.source_channels = list(source_channels)

    def forward(self, x: torch.Tensor) -> OrderedDict[str, torch.Tensor]:
        out = [self.first(x)]
        for block in self.extras:
            x = block(x)
            out.append(x)
        return OrderedDict((str(i), v) for i, v in enumerate(out))


class Backbone(nn.Module):
    """A trunk (part of g) and its SSD source layers (part of h), with the input normalisation they expect.

    Attributes: ``trunk`` (``[B, 3, H, W] → [B, out_channels, H_t, W_t]``), ``sources`` (:class:`SourceLayers`),
    ``out_channels`` (C_t), ``image_mean`` / ``image_std`` (per channel, images in [0, 1]).
    """

    def __init__(
        self,
        trunk: nn.Module,
        out_channels: int,
        sources: SourceLayers,
        image_mean: Sequence[float] = IMAGENET_MEAN,
        image_std: Sequence[float] = IMAGENET_STD,
    ):
        super().__init__()
        self.trunk = trunk
        self.sources = sources
        self.out_channels = int(out_channels)
        self.image_mean = [float(v) for v in image_mean]
        self.image_std = [float(v) for v in image_std]

    @property
    def source_channels(self) -> list[int]:
        return self.sources.source_channels

    def trunk_size(self, image_hw: Sequence[int]) -> tuple[int, int]:
        """(H_t, W_t) of the trunk output for an (H, W) image."""
        return spatial_output_size(self.trunk, image_hw)


# --------------------------------------------------------------------------------------------- VGG16 (paper)
def find_vgg16_weights(weights_path: str | None = None) -> Path | None:
    """The ImageNet VGG16 weight file to use: ``weights_path`` when given (must exist), else torchvision's
    ``vgg16-397923af.pth`` in the torch hub cache (``$TORCH_HOME/hub/checkpoints``), else None."""
    if weights_path:
        p = Path(os.path.expanduser(str(weights_path)))
        if not p.is_file():
            raise FileNotFoundError(f"model.backbone.weights_path: {p} does not exist")
        return p
    p = Path(torch.hub.get_dir()) / "checkpoints" / VGG16_IMAGENET_FILE
    return p if p.is_file() else None


def vgg16_backbone(
    pretrained: bool = True, weights_path: str | None = None, l2norm_scale: float = 20.0, **_ignored
) -> Backbone:
    """Paper backbone: VGG16 to relu4_3 (trunk) + torchvision's SSD300 layers after conv4_3 (sources).

    Sources at a 640×360 input: 80×45×512 (L2Norm), 40×23×1024 (fc7), 20×12×512, 10×6×256, 8×4×256, 6×2×256.
    """
    net = vgg16(weights=None)
    path = find_vgg16_weights(weights_path) if pretrained else None
    if path is not None:
        state = torch.load(path, map_location="cpu", weights_only=True)
        missing, unexpected = net.load_state_dict(state, strict=False)
        if any(k.startswith("features.") for k in missing):
            raise ValueError(f"{path}: not a torchvision VGG16 state dict (missing {missing[:3]} ...)")
        log.info("VGG16 trunk: ImageNet weights from %s", path)
    else:
        log.warning(
            "VGG16 trunk: random initialisation (%s). Put torchvision's %s in %s or set "
            "model.backbone.weights_path to use ImageNet weights.",
            "pretrained=false" if not pretrained else "no ImageNet weight file found",
            VGG16_IMAGENET_FILE,
            Path(torch.hub.get_dir()) / "checkpoints",
        )
    # torchvision's SSD300 extractor: features up to conv4_3 and the layers after it (pool4 … conv11_2).
    ext = SSDFeatureExtractorVGG(net.features, highres=False)
    trunk = ext.features  # conv1_1 … relu4_3 (maxpool3 in ceil mode, as SSD)
    extras = ext.extra
    first = L2Norm(512, l2norm_scale)
    sources = SourceLayers(first, extras, [512, 1024, 512, 256, 256, 256])
    return Backbone(trunk, 512, sources)


# ----------------------------------------------------------------------------------------- narrow VGG (cpu)
def _conv_bn_relu(cin: int, cout: int, k: int = 3, stride: int = 1) -> list[nn.Module]:
    return [nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2, bias=False), nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True)]


def narrow_vgg_backbone(
    trunk_layers: Sequence[Sequence[int]] = ((16, 2), (32, 2), (32, 1), (64, 2), (64, 1)),
    num_extra: int = 3,
    extra_channels: int | None = None,
    l2norm: bool = False,
    **_ignored,
) -> Backbone:
    """CPU backbone: a VGG-style stack of 3×3 conv + BatchNorm + ReLU layers, ``trunk_layers`` =
    ``[(channels, stride), ...]`` (strided convs instead of max pooling: no full-resolution feature maps, which
    dominate CPU time), then ``num_extra`` stride-2 source blocks (1×1 conv to C/2, 3×3 stride-2 conv to
    ``extra_channels``, default C)."""
    layers: list[nn.Module] = []
    cin = 3
    for spec in trunk_layers:
        c, stride = int(spec[0]), int(spec[1])
        layers += _conv_bn_relu(cin, c, 3, stride)
        cin = c
    trunk = nn.Sequential(*layers)
    c = cin
    ce = int(extra_channels or c)
    extras = nn.ModuleList()
    for _ in range(int(num_extra)):
        mid = max(8, ce // 2)
        extras.append(nn.Sequential(*_conv_bn_relu(cin, mid, 1), *_conv_bn_relu(mid, ce, 3, 2)))
        cin = ce
    first = L2Norm(c) if l2norm else nn.Identity()
    return Backbone(trunk, c, SourceLayers(first, extras, [c] + [ce] * int(num_extra)))


BACKBONES = {"vgg16": vgg16_backbone, "narrow_vgg": narrow_vgg_backbone}


def build_backbone(name: str, **kwargs) -> Backbone:
    """The backbone called ``name`` (``vgg16`` or ``narrow_vgg``) with its config keys as ``kwargs``."""
    if name not in BACKBONES:
        raise ValueError(f"model.backbone.name: unknown backbone {name!r}; choose one of {sorted(BACKBONES)}")
    return BACKBONES[name](**kwargs)

