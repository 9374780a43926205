"""Run bookkeeping: instantiating what the config names, the git commit, timing, and ``results.json`` (SPEC §8).

No Lightning here: the callback that stores the run config in checkpoints is
:class:`ego_lightning.callbacks.run_config.RunConfigInCheckpoint`, so entry points that do not train stay light.
"""

from __future__ import annotations

import logging
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from ego_lightning.utils.errors import UserError
from ego_lightning.utils.io import atomic_write_json, json_safe

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
RESULT_KEYS = ("schema_version", "experiment", "stage", "seed", "git_commit", "config", "metrics",
               "metrics_per_class", "references", "timing", "upstream")




def job_process_init(threads: int = 1, parent: int | None = None) -> None:
    """The initializer of a job process (``ProcessPoolExecutor(initializer=job_process_init, initargs=(n,))``):
    ``threads`` torch / OpenMP threads, no progress bars (they would interleave in the parent's log), and on Linux
    the process ends when its parent does (:func:`end_with_parent`; ``parent``: its pid, by default the process
    that spawned this one). ``tables``' runs and table4's rollout rows run in such processes."""
    import os

    end_with_parent(parent)
    os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = str(int(threads))
    os.environ["TQDM_DISABLE"] = "1"
    import torch

    torch.set_num_threads(int(threads))


def end_with_parent(parent: int | None = None) -> None:
    """Ask Linux to send this process SIGTERM when its parent ends (``prctl(PR_SET_PDEATHSIG)``), so a parent stopped
    by a signal leaves no job process running on; elsewhere a no-op (the job then runs to its end). ``parent``: the
    pid that started this process (default: ``multiprocessing.parent_process()``'s, for a process that
    multiprocessing started). A parent that ended before the request was made sends nothing, so if this process's
    parent is no longer ``parent`` it ends now (a ``tables`` stopped while it started a job left that job training
    on)."""
    import ctypes
    import ctypes.util
    import multiprocessing
    import os
    import signal

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # no libc to ask: the job runs to its end, as before
        log.debug("PR_SET_PDEATHSIG unavailable")
        return
    if parent is None and multiprocessing.parent_process() is not None:
        parent = multiprocessing.parent_process().pid
    if parent is not None and os.getppid() != int(parent):
        os.kill(os.getpid(), signal.SIGTERM)


@contextmanager
def exit_on_user_error(code: int = 2) -> Iterator[None]:
    """The entry points' error contract: a :class:`UserError` (its subclasses include a bad data file and a
    wrong checkpoint) becomes ``error: ...`` on stderr and exit ``code``, without a traceback; anything else
    propagates."""
    try:
        yield
    except UserError as e:
        log.error("%s", e)
        print(f"error: {e}", file=sys.stderr)
        sys.exit(code)


def git_commit(cwd: str | Path | None = None) -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=5)
        if out.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def instantiate_dict(cfg: DictConfig | None, what: str) -> list[Any]:
    """Instantiate every ``_target_`` entry of a dict config (callbacks, loggers)."""
    out = []
    if not cfg:
        return out
    for _name, conf in cfg.items():
        if isinstance(conf, DictConfig) and "_target_" in conf:
            log.info("instantiating %s <%s>", what, conf._target_)
            out.append(hydra.utils.instantiate(conf))
    return out


def instantiate_target(cfg: DictConfig, what: str, **kwargs) -> Any:
    """``hydra.utils.instantiate`` with a clear message when the target's module is not there yet."""
    target = cfg.get("_target_", "")
    try:
        return hydra.utils.instantiate(cfg, **kwargs)
    except hydra.errors.InstantiationException as e:
        cause = e.__cause__
        if isinstance(cause, (ImportError, ModuleNotFoundError)) or "Error locating target" in str(e):
            raise UserError(
                f"the {what} '{target}' is not available in this checkout ({cause or e}). "
                "It belongs to a stage that has not been built yet; see the README's status table."
            ) from None
        raise


class Timer:
    """Seconds per named stage, e.g. ``with timer("train"): ...``; ``as_dict()`` adds ``wall_s``."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()
        self.stages: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        t = time.perf_counter()
        try:
            yield
        finally:
            self.stages[f"{name}_s"] = self.stages.get(f"{name}_s", 0.0) + time.perf_counter() - t

    def add(self, name: str, seconds: float) -> None:
        self.stages[f"{name}_s"] = self.stages.get(f"{name}_s", 0.0) + seconds

    def as_dict(self) -> dict:
        return {"wall_s": time.perf_counter() - self.t0, **{k: round(v, 3) for k, v in self.stages.items()}}


def run_config_dict(cfg: DictConfig) -> dict:
    """The resolved run config as plain containers, without Hydra's own node (present in composed test configs)."""
    if "hydra" in cfg:
        cfg = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])
    return OmegaConf.to_container(cfg, resolve=True)


def write_results(path: str | Path, cfg: DictConfig, *, stage: str, metrics: dict, metrics_per_class: dict | None,
                  references: dict | None, timing: dict, upstream: dict | None, extra: dict | None = None) -> dict:
    """Write ``results.json`` atomically with every SPEC §8 key."""
    res = {
        "schema_version": SCHEMA_VERSION,
        "experiment": cfg.get("experiment"),
        "stage": stage,
        "seed": cfg.get("seed"),
        "git_commit": git_commit(Path(__file__).parent),
        "config": run_config_dict(cfg),
        "metrics": metrics,
        "metrics_per_class": metrics_per_class or {},
        "references": references or {},
        "timing": timing,
        "upstream": upstream or {},
    }
    if extra:
        res["extra"] = extra
    res = json_safe(res)
    atomic_write_json(path, res)
    return res
