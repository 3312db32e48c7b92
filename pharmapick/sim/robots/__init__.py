"""The robot registry: one :class:`RobotSpec` per robot (model, controller, executor, workspace, reset support).

Adding a robot is one new module here with its executor and spec, plus one line in :data:`ROBOTS`. Nothing
outside this package tells robots apart by name: the task and the TorchRL env ask the spec.
"""

from __future__ import annotations

from types import MappingProxyType

from pharmapick.sim.robots.gantry import GANTRY
from pharmapick.sim.robots.panda import PANDA
from pharmapick.sim.robots.spec import RobotSpec

__all__ = ["ROBOTS", "RobotSpec", "make_robot"]

ROBOTS = MappingProxyType({spec.name: spec for spec in (GANTRY, PANDA)})
"""Registry name -> robot spec."""
_BY_MODEL = {spec.model: spec for spec in ROBOTS.values()}


def make_robot(name: str | RobotSpec) -> RobotSpec:
    """The spec of a robot by registry name (``gantry``) or robosuite model name (``Gantry``); a spec passes through.

    An unknown name is a one-line ValueError listing the valid robots.
    """
    if isinstance(name, RobotSpec):
        return name
    spec = ROBOTS.get(name) or _BY_MODEL.get(name)
    if spec is None:
        raise ValueError(f"unknown robot {name!r}; valid robots: {', '.join(ROBOTS)}")
    return spec
