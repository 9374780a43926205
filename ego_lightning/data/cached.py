"""What every DataModule here shares: a ``root`` on disk, or (``root`` null) the cached synthetic dataset."""

from __future__ import annotations

from pathlib import Path


class SplitLoaders:
    """Mixin: the three loaders of a LightningDataModule from its ``_loader(split, shuffle)`` (train shuffled)."""

    def train_dataloader(self):
        return self._loader("train", True)

    def val_dataloader(self):
        return self._loader("val", False)

    def test_dataloader(self):
        return self._loader("test", False)


class SyntheticOrRoot(SplitLoaders):
    """Mixin for a LightningDataModule with attributes ``root`` (a folder, or None), ``synthetic`` (the keyword
    arguments of :func:`ego_lightning.data.synthetic.ensure_synthetic`) and ``generation_s``.

    ``prepare_data`` generates the synthetic ``synthetic_kind`` once (cached, locked); ``data_root()`` is the
    folder to read, adding any generation time to ``generation_s`` (reported in ``results.json``'s timing).
    The three loaders come from the DataModule's ``_loader(split, shuffle)``.
    """

    synthetic_kind: str = ""

    def prepare_data(self) -> None:
        if self.root is None:
            self.data_root()

    def data_root(self) -> Path:
        if self.root is not None:
            return Path(self.root).expanduser()
        from ego_lightning.data.synthetic import ensure_synthetic

        out, secs = ensure_synthetic(self.synthetic_kind, return_seconds=True, **self.synthetic)
        self.generation_s += secs
        return out
