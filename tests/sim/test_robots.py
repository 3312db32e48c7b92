"""The robot registry: lookup by name, a one-line error for an unknown robot, and the shared workspace."""

import numpy as np
import pytest
import robosuite

from pharmapick.sim.robots import ROBOTS, make_robot
from pharmapick.sim.robots.gantry import GantryExecutor
from pharmapick.sim.robots.panda import PandaExecutor, panda_controller_config


def test_unknown_robot_is_a_one_line_error_naming_the_valid_ones():
    with pytest.raises(ValueError) as err:
        make_robot("ur5")
    assert str(err.value) == "unknown robot 'ur5'; valid robots: gantry, panda"
    with pytest.raises(ValueError, match="^unknown robot 'UR5'; valid robots: gantry, panda$"):
        robosuite.make("PharmacyPick", robots="UR5")


def test_each_robot_is_found_by_name_model_name_and_spec():
    assert list(ROBOTS) == ["gantry", "panda"]
    gantry, panda = ROBOTS["gantry"], ROBOTS["panda"]
    assert (gantry.model, panda.model) == ("Gantry", "Panda")
    assert make_robot("gantry") is gantry and make_robot("Gantry") is gantry and make_robot(panda) is panda
    assert gantry.executor is GantryExecutor and panda.executor is PandaExecutor
    assert gantry.controller is None and panda.controller is panda_controller_config
    assert gantry.fast_reset and panda.fast_reset  # the Panda drives its joints as servos too (no OSC state)
    with pytest.raises(TypeError):
        ROBOTS["ur5"] = gantry  # the registry is read-only


def test_workspace_bounds_in_metres(gantry_single):
    """0.8 m x 0.8 m table top at z = 0.8 m: 2 cm inside its edges, up to 30 cm above it, 5 mm slack below."""
    env = gantry_single
    low, high = env.workspace_bounds()
    np.testing.assert_allclose(low, [-0.38, -0.38, 0.80, -np.pi], atol=1e-12)
    np.testing.assert_allclose(high, [0.38, 0.38, 1.10, np.pi], atol=1e-12)
    ws = env.robot_spec.workspace
    assert ws.contains(env.table, np.array([0.38, -0.38, 0.796, 0.0]))
    assert not ws.contains(env.table, np.array([0.381, 0.0, 0.85, 0.0]))
    assert not ws.contains(env.table, np.array([0.0, 0.0, 0.794, 0.0]))
    assert ws.contains(env.table, np.array([0.0, 0.0, 1.10, 0.0]))
    assert not ws.contains(env.table, np.array([0.0, 0.0, 1.101, 0]))
    # the gantry adds its joint ranges: x, y within +-0.40 m of its base, and the same table box here
    assert env.executor.in_workspace(np.array([0.38, 0.38, 0.80, 0.0]))
    assert not env.executor.in_workspace(np.array([0.39, 0.0, 0.80, 0.0]))


def test_the_pandas_links_are_gravity_compensated_and_its_cup_is_not():
    """Compiled with gravcomp (set after compiling, MuJoCo would ignore it): the servos hold the arm without sag,
    and the gripper keeps its weight, which the wrist load cell tares."""
    import mujoco
    import robosuite

    env = robosuite.make("PharmacyPick", robots="Panda", scene="single_drug", seed=0)
    try:
        m, d = env.mj_model, env.mj_data
        names = {m.body(b).name for b in range(m.nbody) if m.body_gravcomp[b] > 0}
        assert m.ngravcomp == 8 and names == {*(f"robot0_link{k}" for k in range(1, 8)), "robot0_right_hand"}
        env.fast_reset()
        mujoco.mj_step(m, d, nstep=5)
        assert abs(d.qfrc_gravcomp[env.executor.joint_dof[1]]) > 1.0  # the shoulder carries the arm's weight
    finally:
        env.close()
