"""The future regression network r (paper §III-B, SPEC §4).

    r : [B, K·C_F, H_F, W_F]  (the K most recent feature maps F_{t-K+1} … F_t, concatenated oldest first)
        →  F̂_{t+Δ}  [B, C_F, H_F, W_F]

Layers (fully convolutional, spatial size preserved): ``num_convs`` (7) 5×5 convs with ``hidden`` (256) filters
and ReLU; one layer with ``wide`` (1024) filters of 13×13 extent and ReLU, realised either as a dense 13×13 conv
(``wide_kernel="dense"``, the paper's text) or as a 5×5 conv with dilation 3 (``"dilated"``, the authors' Caffe
code: same 13×13 extent, ~7× fewer weights); then ``C_F`` 1×1 filters without ReLU (the representation F is a
ReLU output, but the authors' last layer is linear). ``width`` multiplies ``hidden`` and ``wide`` (the ``cpu``
preset), never the output, which must equal the hand network's bottleneck ``C_F``.

``residual=True`` (off by default; not in the paper) predicts F_t + r(·) instead of r(·).

Three options (off by default; not in the paper) give the first layer the K frames in a form it can use from few
clips: ``motion=True`` feeds the changes F_t − F_{t−j} (j = K−1 … 1) beside F_t instead of the older maps, so a
still scene is zeros and motion stands out; ``frame_channels=c`` first maps each older frame's C_F channels to c by
one 1×1 conv shared by the older frames, so the first 5×5 layer sees C_F + (K−1)·c channels and K=10 costs little
more to learn than K=1; ``history_init="zero"`` starts the first layer's weights on the older frames at zero, so r
starts as the K=1 network and learns only what the history adds. The newest map F_t always enters whole: K=1 is the
plain r, and every K sees F_t alike.

``attention_heads=n`` (0 by default, off; not in the paper) puts one self-attention block over the map's cells after the
5×5 layers (a non-local block; Wang et al., CVPR 2018), each cell told its place: where a hand
goes is set by things far from it on the map (the trivet, the partner's hands), and a conv must carry that across
its layers cell by cell, where attention reads it in one step. Its output starts at zero, so r starts as without it.

``hypotheses=M`` (1 by default, the paper) makes r give M futures and a selector that scores them (not in the paper;
Rupprecht et al., ICCV 2017, "Learning in an Uncertain World: Representing Ambiguity Through Multiple Hypotheses").
Trained by the paper's L2 alone, r answers an uncertain future (will my hand go now, or in half a second?) with the
mean of its maps, in which h finds the hand weakly or nowhere. With M hypotheses only the best one is trained on
each window (winner takes all, :func:`hypotheses_loss`), so each stays a sharp future, and a small selector on r's
last hidden maps learns which one wins. :meth:`FutureRegressor.forward` returns the selected map, so h and every
user of r see one F̂ as before; :meth:`FutureRegressor.forward_hypotheses` gives all M and the selector's logits.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

WIDE_KERNELS = ("dense", "dilated")
HISTORY_INITS = ("default", "zero")


def _scaled(c: int, width: float) -> int:
    return max(4, round(c * width))


class FutureRegressor(nn.Module):
    """r of the paper; see the module docstring.

    Args:
        feature_channels: C_F of the hand network's F (input channels per frame, and output channels).
        k: number of input frames K.
        hidden, num_convs, kernel_size: the 5×5 layers (256, 7, 5 in the paper).
        wide: filters of the 13×13 layer (1024); ``wide_kernel``: ``"dense"`` or ``"dilated"``.
        width: multiplier on ``hidden`` and ``wide``.
        batch_norm: BatchNorm after each hidden conv (not in the paper).
        residual: predict the change from the newest input map.
        motion: feed the older frames as their changes to the newest, F_t − F_{t−j}.
        frame_channels: channels of a 1×1 conv shared by the older frames before the first layer (None: no such
            conv).
        history_init: ``"default"`` (PyTorch's) or ``"zero"``: the first layer's weights on the older frames.
        hypotheses: M futures with a selector (1: the paper's single F̂).
        coords: two coordinate maps beside the first layer's input (:func:`coordinate_maps`; not in the paper).
        attention_heads: heads of a self-attention block over the cells after the 5×5 layers (0: none;
            :class:`CellAttention`).
    """

    def __init__(
        self,
        feature_channels: int,
        k: int,
        hidden: int = 256,
        num_convs: int = 7,
        kernel_size: int = 5,
        wide: int = 1024,
        wide_kernel: str = "dilated",
        width: float = 1.0,
        batch_norm: bool = False,
        residual: bool = False,
        motion: bool = False,
        frame_channels: int | None = None,
        history_init: str = "default",
        hypotheses: int = 1,
        coords: bool = False,
        attention_heads: int = 0,
    ):
        super().__init__()
        if int(k) < 1:
            raise ValueError(f"K must be >= 1, got {k}")
        if wide_kernel not in WIDE_KERNELS:
            raise ValueError(f"model.regressor.wide_kernel must be one of {WIDE_KERNELS}, got {wide_kernel!r}")
        if kernel_size % 2 != 1:
            raise ValueError(f"model.regressor.kernel_size must be odd for 'same' padding, got {kernel_size}")
        if int(num_convs) < 1:
            raise ValueError(f"model.regressor.num_convs must be >= 1, got {num_convs}")
        self.feature_channels, self.k = int(feature_channels), int(k)
        self.residual, self.motion = bool(residual), bool(motion)
        if frame_channels is not None and int(frame_channels) < 1:
            raise ValueError(f"model.regressor.frame_channels must be >= 1 or null, got {frame_channels}")
        if history_init not in HISTORY_INITS:
            raise ValueError(f"model.regressor.history_init must be one of {HISTORY_INITS}, got {history_init!r}")
        self.frame_proj = None if frame_channels is None else nn.Conv2d(self.feature_channels, int(frame_channels), 1)
        older = self.feature_channels if frame_channels is None else int(frame_channels)
        self.wide_kernel = wide_kernel
        hid, wid = _scaled(hidden, width), _scaled(wide, width)
        self.hidden_channels, self.wide_channels = hid, wid
        layers: list[nn.Module] = []
        self.coords = bool(coords)
        cin = (self.k - 1) * older + self.feature_channels + (2 if self.coords else 0)
        for _ in range(int(num_convs)):
            layers += _block(nn.Conv2d(cin, hid, kernel_size, padding=kernel_size // 2, bias=not batch_norm), hid,
                             batch_norm)
            cin = hid
        heads = int(attention_heads)
        if heads < 0 or (heads and hid % heads):
            raise ValueError(f"model.regressor.attention_heads must be >= 0 and divide r's {hid} hidden channels, "
                             f"got {attention_heads}")
        if heads:
            layers.append(CellAttention(hid, heads))
        if wide_kernel == "dense":
            wide_conv = nn.Conv2d(cin, wid, 13, padding=6, bias=not batch_norm)
        else:
            wide_conv = nn.Conv2d(cin, wid, 5, padding=6, dilation=3, bias=not batch_norm)
        layers += _block(wide_conv, wid, batch_norm)
        self.body = nn.Sequential(*layers)
        if int(hypotheses) < 1:
            raise ValueError(f"model.regressor.hypotheses must be >= 1, got {hypotheses}")
        self.hypotheses = int(hypotheses)
        self.out = nn.Conv2d(wid, self.feature_channels * self.hypotheses, 1)
        self.selector = None if self.hypotheses == 1 else HypothesisSelector(wid, self.hypotheses)
        if history_init == "zero" and self.k > 1:
            with torch.no_grad():
                self.body[0].weight[:, : (self.k - 1) * older].zero_()

    def forward(self, x: Tensor) -> Tensor:
        """``x``: ``[B, K·C_F, H, W]`` (or ``[B, K, C_F, H, W]``, oldest first) → ``[B, C_F, H, W]`` (with M
        hypotheses, the one the selector scores highest)."""
        hyps, logits = self.forward_hypotheses(x)
        if logits is None:
            return hyps[:, 0]
        b, _, c, h, w = hyps.shape
        pick = logits.argmax(1).view(b, 1, 1, 1, 1).expand(b, 1, c, h, w)
        return torch.gather(hyps, 1, pick).squeeze(1)

    def forward_hypotheses(self, x: Tensor) -> tuple[Tensor, Tensor | None]:
        """``x`` as :meth:`forward` → the M futures ``[B, M, C_F, H, W]`` and the selector's logits ``[B, M]`` (None
        for M = 1). The selector reads r's last hidden maps detached: its loss trains it alone, not r."""
        x = self._flat(x)
        b, _, h, w = x.shape
        newest = x[:, -self.feature_channels:]
        inp = self.frames_in(x)
        hidden = self.body(coordinate_maps(inp) if self.coords else inp)
        y = self.out(hidden).view(b, self.hypotheses, self.feature_channels, h, w)
        if self.residual:
            y = y + newest[:, None]
        return y, (None if self.selector is None else self.selector(hidden.detach()))

    def _flat(self, x: Tensor) -> Tensor:
        if x.dim() == 5:
            x = x.flatten(1, 2)
        if x.dim() != 4 or x.shape[1] != self.k * self.feature_channels:
            raise ValueError(
                f"r expects [B, K*C_F = {self.k}*{self.feature_channels}, H, W] (or [B, K, C_F, H, W]), "
                f"got {tuple(x.shape)}"
            )
        return x

    def frames_in(self, x: Tensor) -> Tensor:
        """The first layer's input from ``x`` ``[B, K·C_F, H, W]``: the K−1 older maps (as changes to the newest with
        ``motion``; through the shared 1×1 conv with ``frame_channels``), oldest first, then F_t whole."""
        b, _, h, w = x.shape
        newest = x[:, -self.feature_channels:]
        if self.k == 1:
            return newest
        older = x[:, : -self.feature_channels].view(b, self.k - 1, self.feature_channels, h, w)
        if self.motion:
            older = newest[:, None] - older
        if self.frame_proj is not None:
            older = self.frame_proj(older.flatten(0, 1)).view(b, self.k - 1, -1, h, w)
        return torch.cat([older.flatten(1, 2), newest], dim=1)


def coordinate_maps(x: Tensor) -> Tensor:
    """``x`` ``[B, C, H, W]`` with two more channels, the cells' x and y from −1 to 1 (CoordConv; Liu et al.,
    NeurIPS 2018): a conv layer then knows where on the map it is, so r can put a hand at a place the scene names."""
    b, _, h, w = x.shape
    xs = torch.arange(w, device=x.device, dtype=x.dtype) * (2.0 / max(w - 1, 1)) - 1.0
    ys = torch.arange(h, device=x.device, dtype=x.dtype) * (2.0 / max(h - 1, 1)) - 1.0
    grid = torch.stack([xs.view(1, w).expand(h, w), ys.view(h, 1).expand(h, w)])
    return torch.cat([x, grid.expand(b, 2, h, w)], dim=1)


class CellAttention(nn.Module):
    """Self-attention over the cells of ``[B, C, H, W]`` → ``[B, C, H, W]``, added to its input. Each cell is its
    features plus a learned embedding of its place (:func:`coordinate_maps`' x, y), so a cell can ask where a thing
    is as well as what is there: the answer carries the place of the cells it attends to. The output projection
    starts at zero, so the block starts as the identity."""

    def __init__(self, channels: int, heads: int):
        super().__init__()
        self.place = nn.Conv2d(2, channels, 1)
        self.attn = nn.MultiheadAttention(channels, heads, batch_first=True)
        nn.init.zeros_(self.attn.out_proj.weight)
        nn.init.zeros_(self.attn.out_proj.bias)

    def forward(self, x: Tensor) -> Tensor:
        b, c, h, w = x.shape
        where = self.place(coordinate_maps(x[:, :0]))
        q = (x + where).flatten(2).transpose(1, 2)  # [B, HW, C]
        out, _ = self.attn(q, q, q, need_weights=False)
        return x + out.transpose(1, 2).reshape(b, c, h, w)


class HypothesisSelector(nn.Module):
    """Scores r's M hypotheses from its last hidden maps ``[B, C, H, W]`` → logits ``[B, M]``: a 3×3 conv, then the
    mean and the max over the map (where a hand is matters, and whether one is anywhere), then a linear layer."""

    def __init__(self, channels: int, hypotheses: int, hidden: int = 32):
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(channels, hidden, 3, padding=1), nn.ReLU(inplace=True))
        self.fc = nn.Linear(2 * hidden, hypotheses)

    def forward(self, hidden: Tensor) -> Tensor:
        z = self.conv(hidden)
        return self.fc(torch.cat([z.mean((2, 3)), z.amax((2, 3))], dim=1))


def hypotheses_loss(hyps: Tensor, logits: Tensor, target: Tensor, epsilon: float = 0.05,
                    judge: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
    """The relaxed winner-takes-all loss of M hypotheses ``hyps`` ``[B, M, C, H, W]`` against ``target``
    ``[B, C, H, W]``: per window, ``(1 − ε)`` × the best hypothesis' squared L2 (the paper's loss) ``+ ε`` × the mean
    over all M (so none is left untrained), averaged over the batch; and the selector's cross-entropy ``logits``
    ``[B, M]`` against the best one's index. The best is the one of least L2, or of least ``judge`` ``[B, M]`` where
    given (e.g. how far h's reading of each is from its reading of the truth: the winner is then the one whose hands
    are right). Returns ``(wta, selector, best index [B])``."""
    per = (hyps - target[:, None]).pow(2).flatten(2).sum(2)  # [B, M]
    best = (per if judge is None else judge).detach().argmin(1)
    wta = ((1.0 - epsilon) * per.gather(1, best[:, None]).squeeze(1) + epsilon * per.mean(1)).mean()
    return wta, nn.functional.cross_entropy(logits, best), best


def _block(layer: nn.Module, channels: int, batch_norm: bool) -> list[nn.Module]:
    out = [layer]
    if batch_norm:
        out.append(nn.BatchNorm2d(channels))
    out.append(nn.ReLU(inplace=True))
    return out


def build_regressor(feature_channels: int, k: int, config: dict | None = None) -> FutureRegressor:
    """A :class:`FutureRegressor` from a ``model/regressor`` config node (``preset`` is ignored)."""
    cfg = {key: v for key, v in dict(config or {}).items() if key != "preset"}
    try:
        return FutureRegressor(feature_channels, k, **cfg)
    except TypeError as e:
        raise ValueError(f"model.regressor: {e}") from None


def squared_l2(pred: Tensor, target: Tensor) -> Tensor:
    """The paper's loss: ‖pred − target‖² summed over C, H, W, averaged over the batch. Shapes ``[B, C, H, W]``."""
    if pred.shape != target.shape:
        raise ValueError(f"prediction {tuple(pred.shape)} and target {tuple(target.shape)} differ in shape")
    return (pred - target).pow(2).flatten(1).sum(1).mean()


def receptive_field(num_convs: int = 7, kernel_size: int = 5) -> int:
    """Receptive field (in F cells) of r: ``num_convs`` k×k convs then the 13×13-extent layer."""
    return 1 + num_convs * (kernel_size - 1) + 12


__all__: Sequence[str] = (
    "HISTORY_INITS", "WIDE_KERNELS", "CellAttention", "FutureRegressor", "HypothesisSelector", "build_regressor",
    "coordinate_maps", "hypotheses_loss", "receptive_field", "squared_l2",
)
