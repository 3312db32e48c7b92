"""What the task needs to know about a robot: one :class:`RobotSpec` per robot, listed in the registry."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from pharmapick.sim.workspace import Workspace

if TYPE_CHECKING:
    from robosuite.models.robots.manipulators.manipulator_model import ManipulatorModel

    from pharmapick.sim.executor import GraspExecutor, PickTask


@dataclass(frozen=True)
class RobotSpec:
    """One robot: its robosuite model, controller, grasp executor, workspace and reset support."""

    name: str
    """Registry name, as the ``robot`` config group spells it (gantry | panda)."""
    model: str
    """robosuite robot model name (what ``robosuite.make(..., robots=...)`` takes)."""
    executor: type[GraspExecutor]
    """Executor class: runs one suction-pick attempt with this robot."""
    base_xpos: Callable[[ManipulatorModel, float, float], Sequence[float]]
    """Where the robot's base goes, from (robot model, table top z, table length)."""
    controller: Callable[[], dict] | None = None
    """Builds robosuite's controller config for the task; None: the model's default controller."""
    fast_reset: bool = False
    """The robot keeps no robosuite controller state, so an episode may start with ``PharmacyPick.fast_reset``."""
    workspace: Workspace = field(default_factory=Workspace)
    """Where a grasp pose may lie over the table (the executor adds the robot's own reach)."""
    gravity_compensated: tuple[str, ...] = ()
    """Bodies of the robot model (names without its prefix) compiled with ``gravcomp="1"``: MuJoCo counts
    gravity-compensated bodies when it compiles, so setting ``body_gravcomp`` afterwards does nothing. Not the
    gripper's: the wrist load cell weighs the cup."""

    def make_executor(self, task: PickTask) -> GraspExecutor:
        """This robot's grasp executor on `task`."""
        return self.executor(task, self.workspace)
