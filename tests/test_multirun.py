"""A Hydra multirun from a plain shell, as the README's sweep commands run: no PROJECT_ROOT in the environment, the
working directory as the project root (`conf/paths`), the sweep's runs under ``outputs/multirun/``, the jobs run in
parallel by the joblib launcher (the data they both need generated once, under its lock)."""

from __future__ import annotations

import json
import os
import subprocess
import sys


def test_a_multirun_sweep_runs_from_the_working_directory(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PROJECT_ROOT"}
    env["OMP_WAIT_POLICY"] = "PASSIVE"
    args = ["-m", "+experiment=hand_net", "seed=0,1", "launcher=joblib", "scale=tiny", "debug=fdr", "logger=csv"]
    r = subprocess.run([sys.executable, "-m", "ego_lightning.train", *args], cwd=tmp_path, env=env, check=False,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-4000:]
    runs = sorted((tmp_path / "outputs" / "multirun").glob("*/*_hand_net_seed*"))
    assert [r.name for r in runs] == ["0_hand_net_seed0", "1_hand_net_seed1"], list((tmp_path / "outputs").rglob("*"))
    results = [json.loads((r / "results.json").read_text()) for r in runs]
    assert [r["seed"] for r in results] == [0, 1]
    assert all(r["stage"] == "hand_net" and "f_measure" in json.dumps(r) for r in results)
    assert (tmp_path / "data" / "synthetic").is_dir()  # data under the working directory, not the checkout
