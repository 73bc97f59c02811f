"""Shared fixtures: every random draw in the tests comes from a seeded generator."""

from __future__ import annotations

import numpy as np
import pytest

SEED = 20240611


@pytest.fixture
def rng() -> np.random.Generator:
    """A freshly seeded generator per test, so each test is reproducible on its own."""
    return np.random.default_rng(SEED)
