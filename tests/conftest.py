import numpy as np
import pytest

from jam_sim.config import load_scenario


@pytest.fixture
def cfg():
    return load_scenario("paper_2v2")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def interrupt_collection(monkeypatch):
    """interrupt_collection(n): the n-th rollout collection of train_run raises KeyboardInterrupt (as
    Ctrl-C would); returns a function that restores the real collection."""
    import jam_training.learning.train as train_mod

    real_collect, calls = train_mod.collect, []

    def arm(n: int):
        def interrupted_collect(*args, **kwargs):
            calls.append(1)
            if len(calls) == n:
                raise KeyboardInterrupt
            return real_collect(*args, **kwargs)

        monkeypatch.setattr(train_mod, "collect", interrupted_collect)
        return lambda: monkeypatch.setattr(train_mod, "collect", real_collect)

    return arm
