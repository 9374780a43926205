"""The three datasets in their real on-disk formats (SPEC §2), their Datasets and LightningDataModules.

- ``formats``    the plain readers and writers of the three formats (no torch, no Lightning)
- ``egohands``   EgoHands (labelled hands, MainSplit, future annotations)
- ``videos``     unlabelled first-person interaction videos (K-frame windows, t+Δ targets)
- ``robot_logs`` unlabelled Baxter activity logs (per-arm manipulation samples)
- ``synthetic``  writes the synthetic world in those formats; the data cache
- ``inspect``    ``stats`` / ``show`` of any folder in those formats

CLI: ``python -m ego_lightning.data {generate,stats,show} ...``
"""
