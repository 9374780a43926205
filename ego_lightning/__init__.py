"""ego_lightning: Lee & Ryoo (ICRA 2017) convolutional future regression, on Lightning + Hydra.

Package map (where a change goes):
- ``world``      the seeded synthetic egocentric world (scene state, scripted tasks, renderer)
- ``sim``        Baxter in PyBullet, the head camera's calibration, the robot log generator
- ``data``       on-disk formats (EgoHands, interaction videos, robot logs): readers, writers,
                 Datasets, LightningDataModules, the ``python -m ego_lightning.data`` CLI
- ``models``     plain ``nn.Module`` networks (hand network g/h, future regressor r, manipulation m)
- ``modules``    LightningModules that train them
- ``evaluation`` the paper's metrics and results files
- ``utils``      atomic writes, run bookkeeping, the stage store
"""

import os as _os

# OpenMP threads that busy-wait between parallel regions starve the other process on a shared 2-core machine.
# Must be set before torch is imported; a user's value wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
