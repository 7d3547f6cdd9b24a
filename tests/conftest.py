import numpy as np
import pytest

from jam_sim.config import load_scenario


@pytest.fixture
def cfg():
    return load_scenario("paper_2v2")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
