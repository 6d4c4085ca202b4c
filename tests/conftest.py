"""Shared fixtures: seeded RNG and float64 defaults for exactness tests."""
import pytest
import torch


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield


@pytest.fixture(scope="session", autouse=True)
def _acm_cache(tmp_path_factory):
    """The session's disk cache (automatic allowed-collision matrices, fitted sphere covers) in a temporary folder,
    not the user's."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("TORCH_MANIFOLD_CACHE", str(tmp_path_factory.mktemp("torch_manifold_cache")))
        yield
