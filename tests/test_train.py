"""The train entry point as a user runs it: fast_dev_run, a full tiny run with results.json, resume, DDP, sweeps."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from _pipeline import run_main
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import open_dict

from ego_lightning.config import CONF_DIR
from ego_lightning.utils.run import RESULT_KEYS

ROOT = CONF_DIR.parent


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("data_cache")


def compose_train(overrides, out, data_dir):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=overrides, return_hydra_config=True)
    HydraConfig().set_config(cfg)
    with open_dict(cfg):
        cfg.paths.output_dir = str(out)
        cfg.paths.log_dir = str(out)
        cfg.paths.data_dir = str(data_dir)
        cfg.paths.root_dir = str(ROOT)
        cfg.paths.outputs_dir = str(Path(out).parent / "outputs")  # the stage store too: never the checkout's
    return cfg


def run_cli(args, timeout=600, env_extra=None):
    env = dict(os.environ, PYTHONUNBUFFERED="1", **(env_extra or {}))
    return subprocess.run([sys.executable, "-m", "ego_lightning.train", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, env=env)


def test_fast_dev_run(tmp_path, data_dir):
    from ego_lightning.train import train

    cfg = compose_train(["+experiment=hand_net", "scale=tiny", "debug=fdr", "logger=csv"], tmp_path, data_dir)
    res, objs = train(cfg)
    assert objs["trainer"].fast_dev_run
    assert set(RESULT_KEYS) <= set(res)


def test_no_experiment_is_a_clear_error(tmp_path, data_dir):
    """(The command line prints a UserError as ``error: ...`` with exit 2: tests/test_stages.py runs it.)"""
    from ego_lightning.train import train
    from ego_lightning.utils.errors import UserError

    with pytest.raises(UserError, match=r"no model selected: choose an experiment.*\+experiment=hand_net"):
        train(compose_train([], tmp_path, data_dir))


def test_unknown_key_is_a_clear_error(tmp_path):
    """The entry point's own ``hydra.main`` with these arguments, in this process (the exit status and stderr are
    its own; a command line pays only the imports more)."""
    r = run_main("train", ["+experiment=hand_net", "data.not_a_key=3", f"hydra.run.dir={tmp_path}"], expect_rc=None)
    assert r.returncode != 0 and "not_a_key" in r.stderr and "Traceback" not in r.stderr


def test_ddp_two_processes_on_cpu_give_the_metrics_of_one(tmp_path, data_dir):
    """`trainer=ddp` (CPU, gloo, two processes) trains the hand network; each process validates and tests half the
    split and the records are gathered, so the threshold chosen on validation and the test metrics are those that
    one process gives on the same checkpoint (`eval`). The loss is a mean of per-batch losses (SSD's is normalised
    by each batch's positives), and the batches differ, so it only agrees to 1e-3. Two training batches per process:
    what is compared is the gathering of validation and test, whatever the weights."""
    out = tmp_path / "ddp"
    r = run_cli(["+experiment=hand_net", "scale=tiny", "trainer=ddp", "trainer.max_epochs=1",
                 "trainer.limit_train_batches=2", "logger=csv",
                 f"paths.data_dir={data_dir}", f"hydra.run.dir={out}"])
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads((out / "results.json").read_text())
    assert res["config"]["trainer"]["devices"] == 2
    assert res["metrics"]["f_measure"]["n"] > 0
    assert (out / "checkpoints" / "last.ckpt").is_file()
    (best,) = (out / "checkpoints").glob("epoch_*.ckpt")
    one = tmp_path / "one"
    # one process: `python -m ego_lightning.eval` in this one (no DDP here)
    run_main("eval", [f"ckpt_path={best}", "split=test", f"paths.data_dir={data_dir}", f"hydra.run.dir={one}"])
    two, one = res["metrics"], json.loads((one / "results.json").read_text())["metrics"]
    assert set(one) == set(two)
    exact = [k for k in one if "loss" not in k]  # the test's F at the threshold that validation chose
    assert "f_measure" in exact and "precision" in exact
    assert {k: two[k] for k in exact} == {k: one[k] for k in exact}
    for k in set(one) - set(exact):
        assert two[k] == pytest.approx(one[k], rel=1e-3), k
