"""The manipulation network m (paper §III-C, SPEC §4) and the base-control baseline (paper §IV-D).

    m    : [B, 11] = (Z_t: 7 joints, Y_Rt: (u, v), Y_{R,t+Δ}: (u, v))  ->  [B, 7]
    base : [B, 2]  = (the 2-D hand location)                          ->  [B, 7]

Both are seven fully connected layers with 32, 32, 32, 16, 16, 16 and 7 units (ReLU between, the last linear),
on normalised inputs and outputs; one network per arm. :class:`ManipulationPolicy` holds the networks of every
trained variant and arm with their normalisation statistics: the one object the robot needs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ego_lightning.classes import ARMS

PAPER_HIDDEN: tuple[int, ...] = (32, 32, 32, 16, 16, 16)
INPUT_DIMS = {"ours": 11, "base": 2}


class ManipulationMLP(nn.Module):
    """``in_dim`` -> hidden layers (ReLU) -> ``out_dim`` (linear). Input/output: ``[B, in_dim]`` -> ``[B, out_dim]``."""

    def __init__(self, in_dim: int, hidden: Sequence[int] = PAPER_HIDDEN, out_dim: int = 7):
        super().__init__()
        layers: list[nn.Module] = []
        d = int(in_dim)
        for h in hidden:
            layers += [nn.Linear(d, int(h)), nn.ReLU(inplace=True)]
            d = int(h)
        layers.append(nn.Linear(d, int(out_dim)))
        self.net = nn.Sequential(*layers)
        self.in_dim, self.out_dim = int(in_dim), int(out_dim)

    def forward(self, x: Tensor) -> Tensor:
        if x.dim() != 2 or x.shape[1] != self.in_dim:
            raise ValueError(f"ManipulationMLP expects [B, {self.in_dim}], got {tuple(x.shape)}")
        return self.net(x)


def layer_widths(model: ManipulationMLP) -> list[int]:
    """Output units of each fully connected layer (the paper's 32, 32, 32, 16, 16, 16, 7)."""
    return [m.out_features for m in model.net if isinstance(m, nn.Linear)]


VARIANTS: tuple[str, ...] = tuple(INPUT_DIMS)
TARGETS: tuple[str, ...] = ("offset", "absolute")
_STATS = (("x_mean", 11, 0.0), ("x_std", 11, 1.0), ("z_mean", 7, 0.0), ("z_std", 7, 1.0), ("d_mean", 7, 0.0),
          ("d_std", 7, 1.0))


class ManipulationPolicy(nn.Module):
    """Everything that turns (Z_t, Y_t, Y_{t+Δ}) into joints: one :class:`ManipulationMLP` per (variant, arm)
    (``nets["<variant>_<arm>"]``), the training-split normalisation statistics (buffers ``<stat>_<arm>``:
    ``x_mean/x_std`` [11] of the inputs, ``z_mean/z_std`` [7] of Z_{t+Δ}, ``d_mean/d_std`` [7] of Z_{t+Δ} - Z_t),
    the ``target`` mode, the logs' camera calibration (``camera``: ``CameraCalibration.to_dict()`` or None; the
    pixels of Y are in its plane) and the logs' Δ (``delta``).

    - ``ours``: (Z_t, Y_t, Y_{t+Δ}) -> Z_{t+Δ} (paper Eq. 7); ``target="offset"`` predicts Z_{t+Δ} - Z_t (the
      authors' later code), ``"absolute"`` predicts Z_{t+Δ};
    - ``base``: the paper's base control, Y_{t+Δ} alone -> the 7 joints at that instant (always absolute).
    """

    def __init__(self, variants: Sequence[str] = ("ours",), target: str = "offset",
                 hidden: Sequence[int] = PAPER_HIDDEN, camera: dict | None = None, delta: int | None = None):
        super().__init__()
        variants = tuple(str(v) for v in variants)
        bad = [v for v in variants if v not in VARIANTS]
        if bad or not variants:
            raise ValueError(f"model.variants must be a non-empty subset of {VARIANTS}, got {list(variants)}")
        if target not in TARGETS:
            raise ValueError(f"model.target must be one of {TARGETS}, got {target!r}")
        self.variants, self.target, self.hidden = variants, str(target), tuple(int(h) for h in hidden)
        self.nets = nn.ModuleDict({f"{v}_{a}": ManipulationMLP(INPUT_DIMS[v], self.hidden, 7)
                                   for v in variants for a in ARMS})
        for a in ARMS:
            for name, dim, fill in _STATS:
                self.register_buffer(f"{name}_{a}", torch.full((dim,), fill))
        self.camera: dict | None = dict(camera) if camera else None
        self.delta: int | None = None if delta is None else int(delta)

    # ------------------------------------------------------------------ statistics
    def stat(self, name: str, arm: str) -> Tensor:
        return getattr(self, f"{name}_{arm}")

    def fit_statistics(self, x: np.ndarray, y: np.ndarray) -> None:
        """Fill the statistics buffers from raw training samples x [N, 2, 11], y [N, 2, 7] (arms in ``ARMS`` order)."""
        eps = 1e-6
        for i, a in enumerate(ARMS):
            d = y[:, i] - x[:, i, :7]
            for name, arr in (("x_mean", x[:, i].mean(0)), ("x_std", x[:, i].std(0) + eps),
                              ("z_mean", y[:, i].mean(0)), ("z_std", y[:, i].std(0) + eps),
                              ("d_mean", d.mean(0)), ("d_std", d.std(0) + eps)):
                self.stat(name, a).copy_(torch.as_tensor(arr, dtype=torch.float32))

    # ------------------------------------------------------------------ maths
    def net_out(self, variant: str, arm: str, z_t: Tensor, y_t: Tensor, y_future: Tensor) -> Tensor:
        """The network's normalised output [B, 7] for Z_t [B, 7], Y_t [B, 2], Y_{t+Δ} [B, 2] (raw)."""
        xm, xs = self.stat("x_mean", arm), self.stat("x_std", arm)
        if variant == "ours":
            inp = (torch.cat([z_t, y_t, y_future], dim=1) - xm) / xs
        else:
            inp = (y_future - xm[9:11]) / xs[9:11]
        return self.nets[f"{variant}_{arm}"](inp)

    def decode(self, variant: str, arm: str, out: Tensor, z_t: Tensor) -> Tensor:
        """Joints [B, 7] (radians) from a normalised output [B, 7]."""
        if variant == "ours" and self.target == "offset":
            return z_t + out * self.stat("d_std", arm) + self.stat("d_mean", arm)
        return out * self.stat("z_std", arm) + self.stat("z_mean", arm)

    def encode_target(self, variant: str, arm: str, z_future: Tensor, z_t: Tensor) -> Tensor:
        """The normalised training target [B, 7] for Z_{t+Δ} [B, 7] (the inverse of :meth:`decode`)."""
        if variant == "ours" and self.target == "offset":
            return (z_future - z_t - self.stat("d_mean", arm)) / self.stat("d_std", arm)
        return (z_future - self.stat("z_mean", arm)) / self.stat("z_std", arm)

    def predict_joints(self, variant: str, arm: str, z_t: Tensor, y_t: Tensor, y_future: Tensor) -> Tensor:
        """Ẑ_{t+Δ} [B, 7] radians from Z_t [B, 7], Y_t [B, 2], Y_{t+Δ} [B, 2] (pixels of :attr:`camera`)."""
        return self.decode(variant, arm, self.net_out(variant, arm, z_t, y_t, y_future), z_t)

    @property
    def device(self) -> torch.device:
        return self.x_mean_left.device

    # ------------------------------------------------------------------ checkpoints
    @classmethod
    def from_checkpoint(cls, ckpt: Mapping[str, Any]) -> ManipulationPolicy:
        """The policy (eval mode, on the tensors' device, CPU for a ``map_location="cpu"`` load) of an already
        loaded manipulation checkpoint dict: ``hyper_parameters`` (``variants``, ``target``, ``hidden``),
        ``state_dict`` (keys ``policy.<...>``, or the bare ``<...>`` of checkpoints older than this class) and
        ``ego_lightning`` (``stage``, ``camera``, ``delta``). Reading the file is the caller's job."""
        meta = dict(ckpt.get("ego_lightning") or {})
        if meta.get("stage", "manipulation") != "manipulation":
            raise ValueError(f"not a manipulation checkpoint (stage {meta.get('stage')!r}, expected 'manipulation')")
        hp = dict(ckpt.get("hyper_parameters") or {})
        policy = cls(variants=hp.get("variants", meta.get("variants", ("ours",))),
                     target=hp.get("target", meta.get("target", "offset")), hidden=hp.get("hidden", PAPER_HIDDEN),
                     camera=meta.get("camera"), delta=meta.get("delta"))
        state = ckpt["state_dict"]
        if any(k.startswith("policy.") for k in state):
            state = {k[len("policy."):]: v for k, v in state.items() if k.startswith("policy.")}
        policy.load_state_dict(state)
        return policy.eval()
