"""Reading the project's checkpoints: one file opened once, one error style, plain networks out.

:func:`read` opens a Lightning checkpoint once (``torch.load``) and checks what it is; the ``*_from`` functions
take that loaded dict (never a path, so nothing is opened twice) and return the trained networks:

- :func:`hand_net_from` → :class:`~ego_lightning.models.hand_net.HandNet` (f = h∘g);
- :func:`regressor_from` → :class:`~ego_lightning.models.future.FutureHandPredictor` (h∘r∘g, with the score
  threshold chosen on validation);
- :func:`manipulation_from` → :class:`~ego_lightning.models.manipulation.ManipulationPolicy` (m and base control).

Every checkpoint the training modules write carries ``checkpoint["ego_lightning"] = {"format", "stage",
"run_config", ...}`` (``run_config``: the resolved config of the run, with its upstream checkpoints filled in, so
``ego_lightning.eval`` needs nothing else). A checkpoint of another stage, of an older format, or a file that is
not a checkpoint raises :class:`CheckpointError`, which the entry points print as ``error: ...`` (exit 2).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from ego_lightning.classes import JOINTS, REFERENCE_SIZE
from ego_lightning.utils.errors import UserError

FORMAT = 2
"""Version of the ``ego_lightning`` checkpoint layout; bumped when the saved keys change (2: one data path module)."""

TRAINED_BY = {
    "hand_net": "+experiment=hand_net",
    "regressor": "+experiment=k10",
    "manipulation": "+experiment=manipulation",
    "scene_pretrain": "+experiment=pretrain_g",
}
"""The experiment that writes each stage's checkpoints (for the error messages)."""


class CheckpointError(UserError):
    """A checkpoint that cannot be used here; the message names the file and says what to run."""


def _how_to_train(stage: str) -> str:
    return f"`python -m ego_lightning.train {TRAINED_BY.get(stage, '+experiment=' + stage)}`"


def read(path: str | Path, expect_stage: str | None = None) -> dict[str, Any]:
    """The loaded checkpoint dict of ``path`` (opened once, on the CPU), checked to be an ego_lightning checkpoint
    of the current format and, with ``expect_stage``, of that stage."""
    path = Path(path).expanduser()
    if not path.exists():
        raise CheckpointError(f"{path}: the checkpoint file does not exist")
    if not path.is_file():
        raise CheckpointError(f"{path}: not a file (a checkpoint is a .ckpt file)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - torch raises several types for a file that is not a checkpoint
        raise CheckpointError(f"{path}: not a PyTorch checkpoint ({type(e).__name__}: {str(e)[:200]})") from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise CheckpointError(f"{path}: not a Lightning checkpoint (no 'state_dict')")
    meta = ckpt.get("ego_lightning") or {}
    stage = meta.get("stage")
    if stage is None:
        raise CheckpointError(f"{path}: not an ego_lightning checkpoint (no stage recorded)")
    if meta.get("format") != FORMAT:
        raise CheckpointError(
            f"{path}: a {stage!r} checkpoint of an older ego_lightning (checkpoint format {meta.get('format', 1)}, "
            f"this needs {FORMAT}); retrain it with {_how_to_train(stage)}, and run "
            "`python -m ego_lightning.stages prune` to drop the old stage-store entries")
    if expect_stage is not None and stage != expect_stage:
        raise CheckpointError(f"{path} is a checkpoint of stage {stage!r}; this needs stage {expect_stage!r}, "
                              f"from {_how_to_train(expect_stage)}")
    ckpt["ego_lightning"] = {**meta, "path": str(path.resolve())}
    return ckpt


def in_run(path: str | Path) -> Path:
    """The checkpoint a path names: a ``.ckpt`` file as it is; a run directory's tested checkpoint
    (``results.json`` ``extra.checkpoint``), else its ``checkpoints/last.ckpt``."""
    import json

    path = Path(path).expanduser()
    if not path.is_dir():
        return path
    results = path / "results.json"
    if results.is_file():
        try:
            named = (json.loads(results.read_text()).get("extra") or {}).get("checkpoint")
        except json.JSONDecodeError:
            named = None
        if named and Path(named).is_file():
            return Path(named)
    last = path / "checkpoints" / "last.ckpt"
    if last.is_file():
        return last
    raise CheckpointError(f"{path}: a directory without a checkpoint (no results.json naming one, no "
                          "checkpoints/last.ckpt); give a .ckpt file or a run directory of `ego_lightning.train`")


def meta_of(ckpt: dict) -> dict:
    """The ``ego_lightning`` metadata of a loaded checkpoint (``stage``, ``run_config``, ``path``, ...)."""
    return ckpt.get("ego_lightning") or {}


def _expect(ckpt: dict, stage: str) -> dict:
    meta = meta_of(ckpt)
    if meta.get("stage") != stage:
        raise CheckpointError(f"{meta.get('path', 'checkpoint')} is a checkpoint of stage {meta.get('stage')!r}; "
                              f"this needs stage {stage!r}, from {_how_to_train(stage)}")
    return meta


def _sub_state(ckpt: dict, prefix: str) -> dict:
    return {k[len(prefix):]: v for k, v in ckpt["state_dict"].items() if k.startswith(prefix)}


def _load(module: torch.nn.Module, state: dict, ckpt: dict, what: str) -> None:
    try:
        module.load_state_dict(state)
    except RuntimeError as e:
        raise CheckpointError(f"{meta_of(ckpt).get('path', 'checkpoint')}: its weights do not fit the {what} "
                              f"architecture it records ({str(e)[:300]})") from None


def hand_net_config_of(ckpt: dict) -> dict:
    """The architecture a hand-network checkpoint records: ``backbone``, ``autoencoder``, ``detector``,
    ``image_size`` (the :meth:`HandNet.from_config` arguments)."""
    _expect(ckpt, "hand_net")
    hp = ckpt.get("hyper_parameters") or {}
    try:
        config = {k: hp[k] for k in ("backbone", "autoencoder", "detector", "image_size")}
    except KeyError as e:
        raise CheckpointError(f"{meta_of(ckpt).get('path')}: hyper_parameters lack {e}") from None
    # where g started (model.backbone.trunk_weights) is not needed: the checkpoint's weights are g's
    config["backbone"] = {k: v for k, v in dict(config["backbone"]).items() if k != "trunk_weights"}
    return config


def hand_net_from(ckpt: dict):
    """The trained :class:`HandNet` of a loaded hand-network checkpoint, frozen, in eval mode."""
    from ego_lightning.models.hand_net import HandNet

    net = HandNet.from_config(**hand_net_config_of(ckpt))
    _load(net, _sub_state(ckpt, "net."), ckpt, "hand-network")
    return net.requires_grad_(False).eval()


def regressor_from(ckpt: dict):
    """The :class:`FutureHandPredictor` (g, r and h, and the future head of a run with ``model.future_head``) of a
    loaded regressor checkpoint, in eval mode, with the validation-chosen ``score_threshold``."""
    from ego_lightning.models.future import FutureHandPredictor, make_future_head
    from ego_lightning.models.hand_net import HandNet
    from ego_lightning.models.regressor import build_regressor

    meta = _expect(ckpt, "regressor")
    hp = ckpt.get("hyper_parameters") or {}
    missing = [k for k in ("hand_net_config", "k", "delta") if k not in hp]
    if missing:
        raise CheckpointError(f"{meta.get('path')}: hyper_parameters lack {missing}")
    hc = hp["hand_net_config"]
    hand_net = HandNet.from_config(hc["backbone"], hc["autoencoder"], hc["detector"], hc["image_size"])
    regressor = build_regressor(hand_net.feature_shape()[0], int(hp["k"]), hp.get("regressor"))
    predictor = FutureHandPredictor(hand_net, regressor, int(hp["k"]), int(hp["delta"]),
                                    float(meta.get("score_threshold", 0.5)),
                                    future_head=make_future_head(hand_net) if hp.get("future_head") else None)
    _load(predictor, _sub_state(ckpt, "predictor."), ckpt, "future-regressor")
    predictor.hand_net.requires_grad_(False)
    if predictor.future_head is not None:
        predictor.future_head.requires_grad_(False)
    return predictor.eval()


def future_ssd_from(ckpt: dict, delta: int = 30):
    """A hand network trained on future annotations (``+experiment=hand_net_future1`` / ``hand_net_future2``) as a
    :class:`FutureHandPredictor` with K=1 and no regression (:class:`~ego_lightning.models.future.NewestMap`): its
    detections of the present frame are its prediction of t+Δ (Table IV's "Base SSD"), at its validation threshold."""
    from ego_lightning.models.future import FutureHandPredictor, NewestMap

    net = hand_net_from(ckpt)
    thr = float(meta_of(ckpt).get("score_threshold", 0.5))
    return FutureHandPredictor(net, NewestMap(), 1, int(delta), thr).eval()


def manipulation_from(ckpt: dict):
    """The :class:`ManipulationPolicy` (every trained variant and arm, its normalisation and the logs' camera) of
    a loaded manipulation checkpoint, in eval mode."""
    from ego_lightning.models.manipulation import ManipulationPolicy

    _expect(ckpt, "manipulation")
    meta = meta_of(ckpt)
    where = meta.get("path", "the manipulation checkpoint")
    joints = meta.get("joints")
    if joints is not None and list(joints) != list(JOINTS):
        raise CheckpointError(f"{where}: a manipulation network for the joints {list(joints)}; the simulated Baxter "
                              f"arm needs {list(JOINTS)} (retrain it on logs of those joints with "
                              f"{_how_to_train('manipulation')})")
    for net, out in _output_widths(ckpt["state_dict"]).items():
        if out != len(JOINTS):
            raise CheckpointError(f"{where}: the network {net!r} outputs {out} joint angles; the simulated Baxter arm "
                                  f"has {len(JOINTS)} ({', '.join(JOINTS)})")
    camera = meta.get("camera")
    if camera:
        aspect, need = float(camera["width"]) / float(camera["height"]), REFERENCE_SIZE[0] / REFERENCE_SIZE[1]
        if abs(aspect - need) > 0.01 * need:
            raise CheckpointError(f"{where}: trained on logs of a {camera['width']}x{camera['height']} camera; the "
                                  f"robot's pixels are the {REFERENCE_SIZE[0]}x{REFERENCE_SIZE[1]} plane, so the logs' "
                                  "camera needs its 16:9 aspect (a resized head camera)")
    return ManipulationPolicy.from_checkpoint(ckpt)


def _output_widths(state: dict) -> dict[str, int]:
    """{network name: rows of its last Linear weight} of a manipulation state dict
    (``[policy.]nets.<name>.net.<i>.weight``)."""
    last: dict[str, tuple[int, int]] = {}
    for key, value in state.items():
        parts = key.split(".")
        if "nets" in parts and key.endswith(".weight") and getattr(value, "ndim", 0) == 2:
            i = parts.index("nets")
            name, layer = parts[i + 1], int(parts[-2])
            if layer >= last.get(name, (-1, 0))[0]:
                last[name] = (layer, int(value.shape[0]))
    return {name: rows for name, (_, rows) in last.items()}


def stamp(checkpoint: dict, stage: str, **meta: Any) -> None:
    """What the training modules add in ``on_save_checkpoint``: the format, the stage and ``meta``, kept beside
    what callbacks already stored there (the run config), never replacing it."""
    entry = checkpoint.setdefault("ego_lightning", {})
    entry.update(meta)
    entry["stage"] = stage
    entry["format"] = FORMAT


__all__ = ["FORMAT", "CheckpointError", "future_ssd_from", "hand_net_config_of", "hand_net_from", "manipulation_from",
           "meta_of",
           "read", "regressor_from", "stamp"]
