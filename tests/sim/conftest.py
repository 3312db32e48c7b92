import pytest
import robosuite

import pharmapick.sim.task  # noqa: F401


@pytest.fixture(scope="module")
def gantry_single():
    env = robosuite.make("PharmacyPick", robots="Gantry", scene="single_drug", seed=0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def gantry_multi():
    env = robosuite.make("PharmacyPick", robots="Gantry", scene="multi_drug", seed=1)
    yield env
    env.close()
