"""The volume a grasp pose may lie in: over the pick table, inside its edges, up to a height above it.

One definition for the TorchRL action box (:meth:`Workspace.bounds`) and the executors' check
(:meth:`Workspace.contains`); each robot's executor adds its own reach on top (joint ranges, arm length).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pharmapick.sim.state import TableGeometry


@dataclass(frozen=True)
class Workspace:
    """Where a grasp pose (x, y, z, yaw) may lie relative to the pick table."""

    edge_margin: float = 0.02
    """Keep the pose this far inside the table's edges (m)."""
    max_height: float = 0.30
    """Highest pose above the table top (m)."""
    z_tolerance: float = 0.005
    """How far below the table top an executor still accepts a pose (m): slack for a pose on the table itself."""

    def bounds(self, table: TableGeometry) -> tuple[list[float], list[float]]:
        """(low, high) of a grasp pose (x, y, z, yaw) over the table: the environment's action box."""
        hx, hy = self._half_extent(table)
        ox, oy = table.offset[:2]
        z = table.top_z
        return [ox - hx, oy - hy, z, -np.pi], [ox + hx, oy + hy, z + self.max_height, np.pi]

    def contains(self, table: TableGeometry, pose: np.ndarray) -> bool:
        """True when the pose's position is over the table inside the margin and within the height range."""
        hx, hy = self._half_extent(table)
        x, y, z = pose[:3]
        over_table = abs(x - table.offset[0]) <= hx and abs(y - table.offset[1]) <= hy
        return bool(over_table and table.top_z - self.z_tolerance <= z <= table.top_z + self.max_height)

    def _half_extent(self, table: TableGeometry) -> tuple[float, float]:
        return table.full_size[0] / 2 - self.edge_margin, table.full_size[1] / 2 - self.edge_margin
