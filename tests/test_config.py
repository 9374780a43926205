"""Every config composes; experiments are selected with +experiment; scale presets set sizes together."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from ego_lightning.config import CONF_DIR

EXPERIMENTS = sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml"))


def _compose(overrides, name="train"):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name=name, overrides=overrides, return_hydra_config=True)


def test_there_are_experiments():
    assert {"k1", "k5", "k10"} <= set(EXPERIMENTS)


@pytest.mark.parametrize("experiment", EXPERIMENTS)
@pytest.mark.parametrize("scale", ["tiny", "default", "paper"])
def test_every_experiment_composes(experiment, scale):
    cfg = _compose([f"+experiment={experiment}", f"scale={scale}"])
    assert cfg.experiment == experiment
    assert cfg.scale.name == scale
    assert cfg.model is not None and "_target_" in cfg.model
    assert "_target_" in cfg.data and "_target_" in cfg.trainer
    # everything but the hydra-runtime paths resolves
    OmegaConf.to_container(cfg.scale, resolve=True)


def test_experiment_is_not_in_the_defaults_list():
    text = (CONF_DIR / "train.yaml").read_text()
    assert "- experiment" not in text  # with it, +experiment=k10 fails with "Multiple values for experiment"


def test_data_seed_is_separate_from_training_seed():
    cfg = _compose(["+experiment=k10", "seed=5"])
    assert cfg.seed == 5 and cfg.data_seed == 0
    assert cfg.data.split_seed == 0 and cfg.data.synthetic.seed == 0


def test_scale_sets_image_size_and_schedule():
    tiny, paper = _compose(["+experiment=hand_net", "scale=tiny"]), _compose(["+experiment=hand_net", "scale=paper"])
    assert list(tiny.data.image_size) == [128, 72] and list(paper.data.image_size) == [1280, 720]
    assert list(tiny.model.image_size) == [128, 72]
    assert tiny.trainer.max_epochs == tiny.scale.hand_net.epochs != paper.trainer.max_epochs
    assert (paper.scale.egohands.frames_per_video == 100 and paper.scale.videos.clips == 47
            and paper.scale.robot_logs.logs == 50)


@pytest.mark.parametrize("trainer", ["cpu", "gpu", "ddp"])
def test_trainer_presets_compose(trainer):
    cfg = _compose([f"trainer={trainer}"])
    assert cfg.trainer._target_ == "lightning.pytorch.Trainer"


@pytest.mark.parametrize("launcher,target", [("joblib", "JoblibLauncher"), ("slurm", "SlurmLauncher")])
def test_launcher_presets_compose(launcher, target):
    cfg = _compose([f"launcher={launcher}"])
    assert cfg.hydra.launcher._target_.endswith(target)


def test_unknown_key_is_refused():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match="not_a_key"):
        _compose(["not_a_key=1"])


def test_eval_config_composes():
    cfg = _compose(["ckpt_path=x.ckpt"], name="eval")
    assert cfg.ckpt_path == "x.ckpt"


def test_runs_live_under_outputs():
    cfg = _compose(["+experiment=k10"])
    raw = OmegaConf.to_container(cfg, resolve=False)
    assert raw["hydra"]["run"]["dir"].startswith("${paths.outputs_dir}/runs/")
    assert raw["hydra"]["sweep"]["dir"].startswith("${paths.outputs_dir}/multirun/")
    assert raw["paths"]["outputs_dir"] == "${paths.root_dir}/outputs"
    assert Path(CONF_DIR.parent / "outputs" / ".gitkeep").exists()
