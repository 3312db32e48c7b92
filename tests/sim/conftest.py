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


def _lay_on(task, small: int, big: int) -> None:
    """Lay the box in slot ``big`` flat over the one in slot ``small`` and let them settle."""
    d = task.mj_data
    a, b = task.cell_model.box_qpos[small], task.cell_model.box_qpos[big]
    d.qpos[b : b + 2] = d.qpos[a : a + 2]
    d.qpos[b + 2] = d.qpos[a + 2] + (task.pick.slot_size[small, 2] + task.pick.slot_size[big, 2]) / 2 + 0.001
    d.qpos[b + 3 : b + 7] = d.qpos[a + 3 : a + 7]
    task.placement.settle(100)


@pytest.fixture
def lay_on():
    """``lay_on(task, small, big)``: the box in slot ``big`` laid flat over the one in slot ``small``, settled."""
    return _lay_on
