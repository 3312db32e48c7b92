"""The per-pick state: what the task sets up on reset and the suction, outcome, workspace and interlock code reads.

:class:`PharmacyPick <pharmapick.sim.task.PharmacyPick>` fills one :class:`PickState` (which box body is which
slot, the drug in each slot, the requested slot, the poses the boxes came to rest in, the criteria, the catalogue
and the table) and hands it down; :func:`~pharmapick.sim.outcomes.judge` and
:func:`~pharmapick.sim.interlock.verify` read it with the boxes' current poses (:class:`BoxPoses`), plain arrays.
Dependencies run one way: task -> {suction, outcomes, workspace, interlock} -> state; this module knows nothing of
the task, robosuite or MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from pharmapick.sim.catalogue import Catalogue
from pharmapick.sim.criteria import GraspCriteria

if TYPE_CHECKING:
    import mujoco


@dataclass(frozen=True, eq=False)
class TableGeometry:
    """The pick table: where its top's centre is and its full size."""

    offset: np.ndarray
    """World position (x, y, z) of the centre of the table top (m)."""
    full_size: tuple[float, float, float]
    """Full length, width and thickness of the table (m)."""

    @property
    def top_z(self) -> float:
        """World z of the table top (m)."""
        return float(self.offset[2])


def _no_boxes(*shape: int) -> np.ndarray:
    return np.zeros((0, *shape))


@dataclass(eq=False)
class PickState:
    """One episode's pick as the task set it up; the per-slot arrays are indexed by slot, [N, ...]."""

    criteria: GraspCriteria
    """When an attempt counts as a success, and what the interlock tolerates."""
    catalogue: Catalogue
    """The drugs a slot may hold (masses for the interlock)."""
    table: TableGeometry
    """The pick table."""
    box_body: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """MuJoCo body id of each slot's box, [N]."""
    slot_drugs: list[int] = field(default_factory=list)
    """Catalogue index of the drug in each slot, [N]."""
    target_slot: int = 0
    """The slot of the requested pack (any pack of its drug counts as the requested one)."""
    present: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    """Whether each slot's pack is in the scene, [N] (a scene picked down across requests loses its dispensed
    packs: :attr:`SceneConfig.order_size <pharmapick.sim.scenes.SceneConfig.order_size>`)."""
    slot_size: np.ndarray = field(default_factory=lambda: _no_boxes(3))
    """Full size (m) of the box in each slot as this episode dressed it, [N, 3]."""
    rest_pos: np.ndarray = field(default_factory=lambda: _no_boxes(3))
    """World position of each box once the scene settled, [N, 3] (m): rise is measured against it."""
    rest_up: np.ndarray = field(default_factory=lambda: _no_boxes(3))
    """Each box's z axis once the scene settled, [N, 3]: tilt is measured against it."""
    gravity: float = 9.81
    """Magnitude of the model's gravity (m/s^2): the interlock turns the load cell's newtons into grams with it."""
    mass_spread: float = 0.0
    """How much (a fraction) a pack's mass may differ from its SKU's catalogue mass: the interlock's weight check
    widens by as much (domain randomization's ``pack_mass``; 0 for the clean cell)."""
    slot_lots: list[int] = field(default_factory=list)
    """With printed codes: the index (in its drug's ``lots``) of each slot's stock lot, [N]; empty otherwise."""
    slot_serials: list[str] = field(default_factory=list)
    """With printed codes: each slot's pack serial number (GS1 AI 21), [N]; empty otherwise."""
    today: str = ""
    """The dispensing date (ISO): a pack whose lot expires before it is expired and may not be dispensed."""
    dispensed: set[str] = field(default_factory=set)
    """Serials dispensed so far by this cell (decommissioned, as the EU's verification system records them): a
    serial is dispensed once."""

    @property
    def target_drug(self) -> int:
        """Catalogue index of the requested drug."""
        return self.slot_drugs[self.target_slot]


@dataclass(frozen=True, eq=False)
class BoxPoses:
    """Where each slot's box is now: world positions [N, 3] (m) and rotation matrices [N, 3, 3]."""

    pos: np.ndarray
    rot: np.ndarray

    @property
    def up(self) -> np.ndarray:
        """Each box's z axis in the world, [N, 3]."""
        return self.rot[:, :, 2]


def read_box_poses(data: mujoco.MjData, box_body: np.ndarray) -> BoxPoses:
    """The boxes' current poses from MuJoCo data (copies: later physics steps leave them as they were)."""
    return BoxPoses(data.xpos[box_body], data.xmat[box_body].reshape(-1, 3, 3))


def held_tilt_deg(rot: np.ndarray, rest_up: np.ndarray) -> np.ndarray:
    """How far each box hangs from a good hold (degrees), [N] from rotations [N, 3, 3] and resting z axes [N, 3]: the
    lesser of its tilt from the attitude it rested in and how far its nearest axis is from the vertical (the cup's
    axis). A pack that lay askew (leaning on another in a tote) and hangs square under the cup is held well; one
    that swung away from both is not."""
    up = rot[:, :, 2]
    from_rest = np.degrees(np.arccos(np.clip(np.sum(up * rest_up, axis=1), -1.0, 1.0)))
    squareness = np.degrees(np.arccos(np.clip(np.abs(rot[:, 2, :]).max(axis=1), -1.0, 1.0)))
    return np.minimum(from_rest, squareness)
