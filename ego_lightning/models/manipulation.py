"""The manipulation network m (paper §III-C, SPEC §4) and the base-control baseline (paper §IV-D).

    m    : [B, 11] = (Z_t: 7 joints, Y_Rt: (u, v), Y_{R,t+Δ}: (u, v))  ->  [B, 7]
    base : [B, 2]  = (the 2-D hand location)                          ->  [B, 7]

Both are seven fully connected layers with 32, 32, 32, 16, 16, 16 and 7 units (ReLU between, the last linear),
on normalised inputs and outputs; one network per arm.
"""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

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
