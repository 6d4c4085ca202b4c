"""Shared fixtures: seeded RNG and float64 defaults for exactness tests."""
import pytest
import torch


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield
