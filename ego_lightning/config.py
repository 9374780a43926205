"""Where the Hydra configs live, and reading a scale preset outside Hydra (the data CLI)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
SCALES = ("tiny", "default", "paper")


def load_scale(name: str) -> DictConfig:
    """The ``conf/scale/<name>.yaml`` node, as ``cfg.scale`` holds it inside a Hydra run."""
    path = CONF_DIR / "scale" / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown scale {name!r}: expected one of {', '.join(SCALES)} (no {path})")
    return OmegaConf.load(path)
