"""A Hydra multirun from a plain shell, as the README's sweep command runs: no PROJECT_ROOT in the environment, the
working directory as the project root (`conf/paths`), the sweep's runs under ``outputs/multirun/``."""

from __future__ import annotations

import json
import os
import subprocess
import sys


def test_a_multirun_sweep_runs_from_the_working_directory(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PROJECT_ROOT"}
    env["OMP_WAIT_POLICY"] = "PASSIVE"
    args = ["-m", "+experiment=hand_net", "seed=0", "scale=tiny", "scale.hand_net.epochs=1",
            "scale.hand_net.bypass_epochs=0", "scale.hand_net.recon_epochs=0", "logger=csv"]
    r = subprocess.run([sys.executable, "-m", "ego_lightning.train", *args], cwd=tmp_path, env=env, check=False,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-4000:]
    runs = list((tmp_path / "outputs" / "multirun").glob("*/0_hand_net_seed0"))
    assert len(runs) == 1, list((tmp_path / "outputs").rglob("*"))[:20]
    results = json.loads((runs[0] / "results.json").read_text())
    assert results["stage"] == "hand_net" and "f_measure" in json.dumps(results)
    assert (tmp_path / "data" / "synthetic").is_dir()  # data under the working directory, not the checkout
