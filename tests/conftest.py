import os
import tempfile

import pytest
import torch

torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))


def pytest_configure(config):
    """Runs that a test starts without explicit paths (and their stage-store records) go to a temporary project
    root, never into the checkout's outputs/ and data/ (conf/paths: ``root_dir = $PROJECT_ROOT``)."""
    if "PROJECT_ROOT" not in os.environ:
        os.environ["PROJECT_ROOT"] = tempfile.mkdtemp(prefix="ego_lightning-tests-")


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """All four synthetic kinds at scale tiny, generated once per test session (data seed 3)."""
    from ego_lightning.data.synthetic import generate

    out = tmp_path_factory.mktemp("tiny_data")
    generate("all", "tiny", 3, out)
    return out


@pytest.fixture(scope="session")
def tiny_pipeline(tmp_path_factory):
    """hand network → feature cache → regressor (K=10), trained once per test session at scale tiny by the real
    entry point (`python -m ego_lightning.train +experiment=k10`, from nothing): the chained tests share it.

    Attributes: ``root`` (PROJECT_ROOT: data/, outputs/stages/), ``run`` (the regressor's run dir), ``stdout``,
    ``results`` (its results.json), ``regressor_ckpt``, ``hand_net_ckpt``, ``hand_net_run``."""
    import json
    from types import SimpleNamespace

    from _pipeline import TINY, run_cli

    root = tmp_path_factory.mktemp("tiny_pipeline")
    run = root / "k10"
    r = run_cli("train", ["+experiment=k10", *TINY, "logger=tensorboard", f"hydra.run.dir={run}"], root)
    res = json.loads((run / "results.json").read_text())
    hn = res["upstream"]["hand_net"]
    return SimpleNamespace(root=root, run=run, stdout=r.stdout, results=res, regressor_ckpt=res["extra"]["checkpoint"],
                           hand_net_ckpt=hn["ckpt"], hand_net_run=hn["run_dir"])
