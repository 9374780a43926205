"""The three on-disk formats (SPEC §2) as plain readers, writers and indexes: no torch, no Lightning.

- ``egohands``   EgoHands' ``metadata.mat`` / ``polygons.mat`` / frame folders, polygons -> boxes, MainSplit
- ``videos``     interaction videos' ``index.csv``, clip decoding, ``boxes/*.csv``, K-frame window indices
- ``robot_logs`` Baxter logs' ``logs/*.csv``: columns keyed by name, joint limits, per-arm arrays

The generator (:mod:`ego_lightning.data.synthetic`) writes with these and the Datasets / DataModules
(:mod:`ego_lightning.data.egohands`, ``.videos``, ``.robot_logs``) read with them; nothing here imports either.
"""
