"""Where the Hydra configs live, and reading a scale preset outside Hydra (the data CLI)."""

from __future__ import annotations

import os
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


def set_project_root() -> None:
    """Set ``PROJECT_ROOT`` (read by ``conf/paths``) to the working directory unless the user set it: a multirun's
    sweep dir is resolved before Hydra's runtime config exists, so ``${hydra:runtime.cwd}`` cannot be its root."""
    os.environ.setdefault("PROJECT_ROOT", os.getcwd())
