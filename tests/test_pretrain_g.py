"""g's pretraining stage (``+experiment=pretrain_g``) and the hand network on it (``+experiment=hand_net_pg``),
through the real entry point at tiny scale: the pretraining is trained into the stage store first, the hand
network starts from its checkpoint and keeps that g frozen, and a regressor on ``hand_net_experiment=hand_net_pg``
finds that hand network by its key."""

import json
import math

import pytest
import torch
from _pipeline import TINY, run_main
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from ego_lightning import checkpoints, pipeline
from ego_lightning.config import CONF_DIR
from ego_lightning.models.hand_net import HandNet
from ego_lightning.models.scene_head import SCENE_CLASSES, heat_targets, peak_errors
from ego_lightning.utils import stages as store


def _cfg(root, *over):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="train", overrides=[*over, *TINY, f"paths.root_dir={root}",
                                                       f"paths.output_dir={root}/run", f"paths.log_dir={root}/run"])


def test_heat_targets_mark_each_thing_at_its_centre_cell_and_peaks_are_measured_in_reference_pixels():
    labels = [[("trivet", 36.0, 12.0, 52.0, 28.0), ("my_right", 0.0, 0.0, 8.0, 8.0)], []]
    heat, wh, mask = heat_targets(labels, (9, 16), 8.0)
    t = SCENE_CLASSES.index("trivet")
    assert heat.shape == (2, len(SCENE_CLASSES), 9, 16) and heat[1].sum() == 0
    assert heat[0, t, 2, 5] == 1.0 and heat[0, t].sum() < 9  # centre (44, 20) px: cell (5, 2) at stride 8
    assert mask[0, 0, 2, 5] == 1.0 and wh[0, :, 2, 5].tolist() == pytest.approx([math.log(2.0)] * 2)
    logits = torch.full((1, len(SCENE_CLASSES), 9, 16), -5.0)
    logits[0, t, 2, 7] = 5.0  # two cells (16 px of 128) right of the trivet: 160 px of 1280
    assert peak_errors(logits, labels[:1], 8.0, (128, 72))["trivet"] == [pytest.approx(160.0)]


def test_hand_net_pg_trains_the_pretraining_first_keeps_its_g_and_a_regressor_finds_it(tmp_path):
    r = run_main("train", ["+experiment=hand_net_pg", *TINY], root=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    pre_runs = list((tmp_path / "outputs" / "stages" / "scene_pretrain").glob("*/results.json"))
    assert len(pre_runs) == 1
    pre = json.loads(pre_runs[0].read_text())
    assert pre["stage"] == "scene_pretrain" and math.isfinite(pre["metrics"]["peak_px_trivet"]["mean"])
    assert pre["upstream"]["data_versions"] == {"videos": pipeline.kind_version("videos")}

    (run_json,) = (tmp_path / "outputs" / "runs" / "hand_net_pg").glob("*/results.json")
    run = json.loads(run_json.read_text())
    got = run["upstream"]["pretrained_g"]
    assert got["source"] == "trained"
    pre_state = checkpoints.read(got["ckpt"], expect_stage="scene_pretrain")["state_dict"]
    net = checkpoints.hand_net_from(checkpoints.read(run["extra"]["checkpoint"], expect_stage="hand_net"))
    # frozen through the whole hand-network training: g is the pretraining's, BatchNorm statistics included
    for prefix, part in (("trunk.", net.backbone.trunk), ("encoder.", net.autoencoder.encoder)):
        for k, v in part.state_dict().items():
            assert torch.equal(v, pre_state[prefix + k]), prefix + k

    # the regressor's upstream key, found without training, is this registered run's, and so is that of table4's
    # perception (the choice reaches the upstream's own upstream)
    k10 = _cfg(tmp_path, "+experiment=k10", "hand_net_experiment=hand_net_pg")
    keys = pipeline.upstream_keys(k10)
    rec = store.lookup(tmp_path / "outputs" / "stages", "hand_net", keys["hand_net"])
    assert rec is not None and rec["run_dir"] == str(run_json.parent)
    table4 = pipeline.upstream_keys(_cfg(tmp_path, "+experiment=table4", "hand_net_experiment=hand_net_pg"))
    assert table4["regressor"] == pipeline.store_key(k10, keys)["key"]

    # eval rebuilds the hand network from its checkpoint alone, the pretraining's file gone
    from ego_lightning.eval import module_from

    hn_ckpt = checkpoints.read(run["extra"]["checkpoint"], expect_stage="hand_net")
    moved = tmp_path / "moved.ckpt"
    (tmp_path / got["ckpt"]).rename(moved)
    rebuilt = module_from(hn_ckpt)
    for k, v in rebuilt.net.backbone.trunk.state_dict().items():
        assert torch.equal(v, pre_state["trunk." + k]), k
    moved.rename(got["ckpt"])

    # a checkpoint of another stage as g's start is a clear error naming the key and the stage it needs
    bb = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "model" / "backbone" / "cpu.yaml"))
    ae = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "model" / "autoencoder" / "cpu.yaml"))
    with pytest.raises(ValueError, match="trunk_weights.*stage 'hand_net'.*pretrain_g"):
        HandNet.from_config({**bb, "trunk_weights": run["extra"]["checkpoint"]}, ae, {}, (128, 72))
    from ego_lightning.modules.hand_net import HandNetModule

    mcfg = OmegaConf.to_container(_cfg(tmp_path, "+experiment=hand_net_pg").model, resolve=True)
    mcfg.pop("_target_"), mcfg.pop("_convert_", None)
    with pytest.raises(ValueError, match="trunk_weights=stage needs"):
        HandNetModule(**mcfg)
