"""Robot logs: columns by name, samples per arm with Δ, raw samples of a disjoint split, bad input."""

import numpy as np
import pytest

from ego_lightning.classes import JOINTS
from ego_lightning.data import robot_logs as rl
from ego_lightning.data.errors import DataFormatError


def columns(n=100, seed=0):
    rng = np.random.default_rng(seed)
    cols = {"t": np.arange(n) / 30.0}
    for arm in ("left", "right"):
        cols[f"{arm}_u"] = rng.uniform(0, 640, n)
        cols[f"{arm}_v"] = rng.uniform(0, 360, n)
        for j in JOINTS:
            cols[f"{arm}_{j}"] = rng.uniform(-1, 1, n)
    return cols


def test_round_trip_and_columns_keyed_by_name(tmp_path):
    cols = columns()
    rl.write_log(tmp_path / "a.csv", cols)
    back = rl.read_log(tmp_path / "a.csv")
    for c in rl.LOG_COLUMNS:
        np.testing.assert_allclose(back[c], cols[c], atol=1e-6)
    # alphabetical column order (as Baxter's joint_states) reads the same values
    order = sorted(rl.LOG_COLUMNS)
    arr = np.stack([cols[c] for c in order], 1)
    np.savetxt(tmp_path / "b.csv", arr, delimiter=",", header=",".join(order), comments="", fmt="%.6f")
    back2 = rl.read_log(tmp_path / "b.csv")
    np.testing.assert_allclose(back2["right_e1"], cols["right_e1"], atol=1e-6)


def test_samples_pair_t_with_t_plus_delta():
    cols = columns(100)
    ds = rl.RobotLogSamples([cols], "right", delta=30)
    assert len(ds) == 70
    x, y = ds[5]
    z = np.stack([cols[f"right_{j}"] for j in JOINTS], 1)
    np.testing.assert_allclose(x[:7], z[5], atol=1e-6)
    np.testing.assert_allclose(x[7:9], [cols["right_u"][5], cols["right_v"][5]], rtol=1e-6)
    np.testing.assert_allclose(x[9:11], [cols["right_u"][35], cols["right_v"][35]], rtol=1e-6)
    np.testing.assert_allclose(y, z[35], atol=1e-6)


def test_both_arms_side_by_side():
    cols = columns(100)
    ds = rl.RobotLogSamples([cols], "both", delta=30)
    x, y = ds[5]
    assert ds.x.shape == (70, 2, 11) and ds.y.shape == (70, 2, 7)
    for row, arm in enumerate(("left", "right")):
        np.testing.assert_allclose(x[row, :7], [cols[f"{arm}_{j}"][5] for j in JOINTS], atol=1e-6)
        np.testing.assert_allclose(y[row], [cols[f"{arm}_{j}"][35] for j in JOINTS], atol=1e-6)


def test_datamodule_yields_raw_samples_of_disjoint_logs(tmp_path):
    for i in range(10):
        rl.write_log(tmp_path / "logs" / f"log_{i:02d}.csv", columns(80, seed=i))
    dm = rl.RobotLogDataModule(root=str(tmp_path), delta=30)
    dm.setup()
    assert dm.root_dir == tmp_path
    assert not set(dm.split["train"]) & (set(dm.split["test"]) | set(dm.split["val"]))
    for split in ("train", "val", "test"):  # each split holds exactly its own logs' samples, unscaled
        logs = [rl.read_log(tmp_path / "logs" / f"{n}.csv") for n in dm.split[split]]
        np.testing.assert_array_equal(dm.datasets[split].x, rl.RobotLogSamples(logs, "right", 30).x)
    xb, yb = next(iter(dm.test_dataloader()))  # batches are raw radians and pixels: the model normalises
    assert xb.shape[1:] == (11,) and yb.shape[1:] == (7,)
    first = rl.read_log(tmp_path / "logs" / f"{dm.split['test'][0]}.csv")
    np.testing.assert_allclose(xb[0, :7].numpy(), [first[f"right_{j}"][0] for j in JOINTS], atol=1e-6)
    np.testing.assert_allclose(xb[0, 7:].numpy(), [first["right_u"][0], first["right_v"][0], first["right_u"][30],
                                                   first["right_v"][30]], rtol=1e-6)
    np.testing.assert_allclose(yb[0].numpy(), [first[f"right_{j}"][30] for j in JOINTS], atol=1e-6)
    assert not hasattr(dm, "norm")


def write_raw(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")


def test_missing_columns_named(tmp_path):
    header = [c for c in rl.LOG_COLUMNS if c != "left_w2"]
    write_raw(tmp_path / "x.csv", header, [[0.0] * len(header)])
    with pytest.raises(DataFormatError, match=r"x.csv \[left_w2\]: missing columns"):
        rl.read_log(tmp_path / "x.csv")


def test_nan_names_the_row(tmp_path):
    rows = [[i / 30] + [0.0] * (len(rl.LOG_COLUMNS) - 1) for i in range(5)]
    rows[3][5] = float("nan")
    write_raw(tmp_path / "x.csv", rl.LOG_COLUMNS, rows)
    with pytest.raises(DataFormatError, match=r"x.csv \[row 5\]: NaN/inf in columns \['left_e0'\]"):
        rl.read_log(tmp_path / "x.csv")


def test_non_increasing_time_names_the_row(tmp_path):
    rows = [[t] + [0.0] * (len(rl.LOG_COLUMNS) - 1) for t in (0.0, 0.1, 0.1, 0.2)]
    write_raw(tmp_path / "x.csv", rl.LOG_COLUMNS, rows)
    with pytest.raises(DataFormatError, match=r"x.csv \[row 4, column t\]: time t is not strictly increasing"):
        rl.read_log(tmp_path / "x.csv")


def test_skip_bad_logs(tmp_path, caplog):
    for i in range(4):
        rl.write_log(tmp_path / "logs" / f"log_{i}.csv", columns(60, seed=i))
    (tmp_path / "logs" / "log_9.csv").write_text("t,left_u\n0,1\n")
    with pytest.raises(DataFormatError, match="log_9.csv"):
        rl.RobotLogDataModule(root=str(tmp_path)).setup()
    dm = rl.RobotLogDataModule(root=str(tmp_path), skip_bad=True)
    with caplog.at_level("WARNING"):
        dm.setup()
    assert "skipped 1 bad robot logs" in caplog.text
