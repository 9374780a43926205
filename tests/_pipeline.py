"""Running the real entry points from tests, shared by the chained-stage tests: :func:`run_cli` in a subprocess, as
a user would (the command line's own contract: exit status, stderr without a traceback), and :func:`run_main`, the
same module's ``__main__`` (its ``hydra.main`` / ``argparse`` with these arguments) in this process, where a test
checks what a run writes rather than the process around it: the seconds of imports a fresh interpreter pays
(torch, Lightning, Hydra) are already paid here."""

from __future__ import annotations

import io
import logging
import os
import runpy
import subprocess
import sys
import traceback
import warnings
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TINY = ["scale=tiny", "scale.hand_net.epochs=1", "scale.regressor.epochs=1"]
"""The smallest chain that still trains every stage once."""


def run_cli(module: str, args: list[str], root: Path, timeout: int = 300, expect_rc: int | None = 0):
    """``python -m ego_lightning.<module> <args>`` with data and outputs under ``root``."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", PROJECT_ROOT=str(root))
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # idle OpenMP threads yield: a shared CPU stays usable
    r = subprocess.run([sys.executable, "-m", f"ego_lightning.{module}", *args], check=False, cwd=ROOT,
                       capture_output=True, text=True, timeout=timeout, env=env)
    if expect_rc is not None:
        assert r.returncode == expect_rc, (r.stdout[-2000:], r.stderr[-4000:])
    return r


def run_main(module: str, args: list[str], root: Path | None = None, expect_rc: int | None = 0):
    """``python -m ego_lightning.<module> <args>`` run in this process (``runpy`` as ``__main__``, ``sys.argv`` set,
    the working directory the checkout, ``PROJECT_ROOT=root`` when given): a :class:`subprocess.CompletedProcess`
    with its exit status (``SystemExit``'s code; an uncaught exception is 1, its traceback in ``stderr``) and what it
    printed. Hydra's global state, the root logger's handlers (Hydra's job logging points them at the run's files)
    and torch's thread count are put back afterwards. Not for ``trainer=ddp``: its launcher re-runs ``sys.argv``."""
    import torch
    from hydra.core.global_hydra import GlobalHydra

    argv, cwd, env_root = sys.argv[:], os.getcwd(), os.environ.get("PROJECT_ROOT")
    root_logger = logging.getLogger()
    handlers, level, threads = root_logger.handlers[:], root_logger.level, torch.get_num_threads()
    out, err = io.StringIO(), io.StringIO()
    rc = 0
    GlobalHydra.instance().clear()
    try:
        if root is not None:
            os.environ["PROJECT_ROOT"] = str(root)
        os.chdir(ROOT)
        sys.argv = [f"ego_lightning/{module}", *args]
        with redirect_stdout(out), redirect_stderr(err), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # runpy: the module is imported already
            try:
                runpy.run_module(f"ego_lightning.{module}", run_name="__main__", alter_sys=True)
            except SystemExit as e:
                rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
                if not isinstance(e.code, (int, type(None))):
                    print(e.code, file=sys.stderr)
            except Exception:  # what the interpreter would print before exiting with 1
                traceback.print_exc()
                rc = 1
    finally:
        sys.argv = argv
        os.chdir(cwd)
        if env_root is None:
            os.environ.pop("PROJECT_ROOT", None)
        else:
            os.environ["PROJECT_ROOT"] = env_root
        for h in root_logger.handlers[:]:
            if h not in handlers:
                root_logger.removeHandler(h)
                if isinstance(h, logging.FileHandler):
                    h.close()
        for h in handlers:
            if h not in root_logger.handlers:
                root_logger.addHandler(h)
        root_logger.setLevel(level)
        torch.set_num_threads(threads)
        GlobalHydra.instance().clear()
    r = subprocess.CompletedProcess([sys.executable, "-m", f"ego_lightning.{module}", *args], rc, out.getvalue(),
                                    err.getvalue())
    if expect_rc is not None:
        assert r.returncode == expect_rc, (r.stdout[-2000:], r.stderr[-4000:])
    return r
