"""The volume a grasp pose may lie in: over the pick table, inside its edges, up to a height above it.

One definition for the TorchRL action box (:meth:`Workspace.bounds`) and the executors' check
(:meth:`Workspace.contains`); each robot's executor adds its own reach on top (joint ranges, arm length).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pharmapick.sim.task import PharmacyPick


@dataclass(frozen=True)
class Workspace:
    """Where a grasp pose (x, y, z, yaw) may lie relative to the task's table."""

    edge_margin: float = 0.02
    """Keep the pose this far inside the table's edges (m)."""
    max_height: float = 0.30
    """Highest pose above the table top (m)."""
    z_tolerance: float = 0.005
    """How far below the table top an executor still accepts a pose (m): slack for a pose on the table itself."""

    def bounds(self, task: PharmacyPick) -> tuple[list[float], list[float]]:
        """(low, high) of a grasp pose (x, y, z, yaw) over the table: the environment's action box."""
        hx, hy = self._half_extent(task)
        ox, oy = task.table_offset[:2]
        z = task.table_z
        return [ox - hx, oy - hy, z, -np.pi], [ox + hx, oy + hy, z + self.max_height, np.pi]

    def contains(self, task: PharmacyPick, pose: np.ndarray) -> bool:
        """True when the pose's position is over the table inside the margin and within the height range."""
        hx, hy = self._half_extent(task)
        x, y, z = pose[:3]
        over_table = abs(x - task.table_offset[0]) <= hx and abs(y - task.table_offset[1]) <= hy
        return bool(over_table and task.table_z - self.z_tolerance <= z <= task.table_z + self.max_height)

    def _half_extent(self, task: PharmacyPick) -> tuple[float, float]:
        return task.table_full_size[0] / 2 - self.edge_margin, task.table_full_size[1] / 2 - self.edge_margin
