import os

import pytest
import torch

torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """All three synthetic kinds at scale tiny, generated once per test session (data seed 3)."""
    from ego_lightning.data.synthetic import generate

    out = tmp_path_factory.mktemp("tiny_data")
    generate("all", "tiny", 3, out)
    return out
