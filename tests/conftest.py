import os
import tempfile

import pytest
import torch

torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))


def pytest_configure(config):
    """Runs that a test starts without explicit paths (and their stage-store records) go to a temporary project
    root, never into the checkout's outputs/ and data/ (conf/paths: ``root_dir = $PROJECT_ROOT``)."""
    if "PROJECT_ROOT" not in os.environ:
        os.environ["PROJECT_ROOT"] = tempfile.mkdtemp(prefix="ego_lightning-tests-")


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """All three synthetic kinds at scale tiny, generated once per test session (data seed 3)."""
    from ego_lightning.data.synthetic import generate

    out = tmp_path_factory.mktemp("tiny_data")
    generate("all", "tiny", 3, out)
    return out
