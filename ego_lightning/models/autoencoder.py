"""The paper's convolutional auto-encoder (§III-B, SPEC §4), inserted between the trunk and SSD's source layers.

Encoder: five 5×5 convolutions with 512, 256, 128, 64, 256 filters, "same" padding, the last with stride 2 and
no pooling anywhere. Its output is the scene representation **F**. Decoder: five 5×5 transposed convolutions
with 256, 64, 128, 256, 512 filters, the first with stride 2 (undoing the encoder's), so the decoder output has
the trunk map's size and stands in for it (conv4_3 in the paper's VGG16).

``width`` multiplies every filter count except the decoder's last, which always restores the trunk's channel
count ``in_channels`` (512 for VGG16 relu4_3, as in the paper) so any trunk can feed SSD's source layers.
Every layer is followed by ReLU (and BatchNorm before it when ``batch_norm``), the bottleneck included, so F ≥ 0.

``residual=True`` (the CPU preset; not in the paper) adds a shortcut around each stride-1 layer (identity, or a
1×1 conv where the channel count changes): ``y = ReLU(BN(conv(x)) + shortcut(x))``. The two stride-2 layers that
cross the bottleneck stay plain, so F is still the only path from g to h. Without shortcuts the ten extra plain
layers train far too slowly from scratch for a CPU schedule (figures in the README's hand-network deviations).

Shapes: ``encode``: ``[B, in_channels, H_t, W_t] → F [B, C_F, ceil(H_t/2), ceil(W_t/2)]`` with
``C_F = round(256 · width)``; ``decode``: ``F → [B, in_channels, H_t, W_t]`` (``H_t, W_t`` given, since a stride-2
layer cannot tell an even size from the odd one below it).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

PAPER_ENCODER = (512, 256, 128, 64, 256)
PAPER_DECODER = (256, 64, 128, 256, 512)


def _scaled(channels: Sequence[int], width: float) -> list[int]:
    return [max(4, int(round(c * width))) for c in channels]


class ConvAutoEncoder(nn.Module):
    """Five 5×5 convs (last stride 2) and five 5×5 deconvs (first stride 2); see the module docstring."""

    def __init__(
        self,
        in_channels: int,
        encoder_channels: Sequence[int] = PAPER_ENCODER,
        decoder_channels: Sequence[int] = PAPER_DECODER,
        width: float = 1.0,
        kernel_size: int = 5,
        batch_norm: bool = False,
        residual: bool = False,
    ):
        super().__init__()
        if len(encoder_channels) < 1 or len(decoder_channels) < 1:
            raise ValueError("model.autoencoder: encoder_channels and decoder_channels must not be empty")
        if kernel_size % 2 != 1:
            raise ValueError(f"model.autoencoder.kernel_size must be odd for 'same' padding, got {kernel_size}")
        k, p = int(kernel_size), int(kernel_size) // 2
        enc = _scaled(encoder_channels, width)
        dec = _scaled(decoder_channels, width)[:-1] + [int(in_channels)]
        self.in_channels = int(in_channels)
        self.encoder_channels = enc
        self.decoder_channels = dec
        self.bottleneck_channels = enc[-1]

        self.residual = bool(residual)
        layers: list[nn.Module] = []
        cin = self.in_channels
        for i, c in enumerate(enc):
            stride = 2 if i == len(enc) - 1 else 1
            conv = nn.Conv2d(cin, c, k, stride=stride, padding=p, bias=not batch_norm)
            layers += _layer(conv, cin, c, batch_norm, residual and stride == 1)
            cin = c
        self.encoder = nn.Sequential(*layers)

        self.up = nn.ConvTranspose2d(cin, dec[0], k, stride=2, padding=p, bias=not batch_norm)
        self.up_act = nn.Sequential(*_block(None, dec[0], batch_norm))
        layers = []
        cin = dec[0]
        for c in dec[1:]:
            deconv = nn.ConvTranspose2d(cin, c, k, stride=1, padding=p, bias=not batch_norm)
            layers += _layer(deconv, cin, c, batch_norm, residual)
            cin = c
        self.decoder = nn.Sequential(*layers)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Trunk map ``[B, in_channels, H_t, W_t]`` → F ``[B, C_F, ceil(H_t/2), ceil(W_t/2)]``."""
        return self.encoder(x)

    def decode(self, f: torch.Tensor, output_hw: Sequence[int]) -> torch.Tensor:
        """F ``[B, C_F, h, w]`` → ``[B, in_channels, H_t, W_t]`` with ``(H_t, W_t) = output_hw``
        (``ceil(H_t/2) == h`` and ``ceil(W_t/2) == w`` must hold)."""
        if f.dim() != 4 or f.shape[1] != self.bottleneck_channels:
            raise ValueError(
                f"F must be [B, {self.bottleneck_channels}, h, w] for this auto-encoder, got {tuple(f.shape)}"
            )
        ht, wt = int(output_hw[0]), int(output_hw[1])
        if (ht + 1) // 2 != f.shape[-2] or (wt + 1) // 2 != f.shape[-1]:
            raise ValueError(
                f"F of spatial size {tuple(f.shape[-2:])} does not come from a trunk map of {ht}x{wt} "
                f"(expected {(ht + 1) // 2}x{(wt + 1) // 2}); pass the image size F was computed at"
            )
        x = self.up_act(self.up(f, output_size=[ht, wt]))
        return self.decoder(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Reconstruction ``decode(encode(x))`` of a trunk map, same shape as ``x``."""
        return self.decode(self.encode(x), x.shape[-2:])


class _Residual(nn.Module):
    """``ReLU(BN(layer(x)) + shortcut(x))`` with an identity or 1×1-conv shortcut."""

    def __init__(self, layer: nn.Module, cin: int, cout: int, batch_norm: bool):
        super().__init__()
        self.layer = layer
        self.norm = nn.BatchNorm2d(cout) if batch_norm else nn.Identity()
        self.shortcut = nn.Identity() if cin == cout else nn.Conv2d(cin, cout, 1, bias=False)
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.norm(self.layer(x)) + self.shortcut(x))


def _layer(layer: nn.Module, cin: int, cout: int, batch_norm: bool, residual: bool) -> list[nn.Module]:
    return [_Residual(layer, cin, cout, batch_norm)] if residual else _block(layer, cout, batch_norm)


def _block(layer: nn.Module | None, channels: int, batch_norm: bool) -> list[nn.Module]:
    out = [layer] if layer is not None else []
    if batch_norm:
        out.append(nn.BatchNorm2d(channels))
    out.append(nn.ReLU(inplace=True))
    return out
