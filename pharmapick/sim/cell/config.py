"""The cell's options: the overhead camera, the segmentation, physics, the table, randomization and printed codes.

One typed :class:`CellConfig` goes to :class:`~pharmapick.sim.task.PharmacyPick`; the training schema's ``env``
group (:class:`pharmapick.training.config.EnvConfig`) is one, so each default and each name is declared here once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pharmapick.sim.faults import FaultsConfig
from pharmapick.sim.randomization import RandomizationConfig
from pharmapick.validation import setting

SEGMENTATION_MODES = ("geometric", "render", "none")
"""Instance segmentation: a second render pass with segment colours (``render``), or from depth and the true box
poses (``geometric``, ~10x cheaper, equal except on boundary pixels), or none."""
CAMERA_SIDE_PX = (16, 2048)
"""The overhead camera's width and height may each lie in this range (pixels)."""
CODES_MODES = ("auto", True, False)
"""``codes``: auto (on when every drug of the catalogue has a GTIN and lots), or on or off."""


@dataclass
class CellConfig:
    """The simulated cell around the picks: camera, segmentation, physics, table, randomization, codes."""

    camera_width: int = setting(256, ge=CAMERA_SIDE_PX[0], le=CAMERA_SIDE_PX[1])
    """Overhead camera width (pixels; the paper uses 256x256)."""
    camera_height: int = setting(256, ge=CAMERA_SIDE_PX[0], le=CAMERA_SIDE_PX[1])
    """Overhead camera height (pixels)."""
    camera_above_table: float = setting(0.70, ge=0.3, le=2.5)
    """The overhead camera's height above the table (m): 0.70 sees ~0.44 m of it (fovy 35 degrees); the tote scene
    uses 1.05 to see its 0.60 x 0.40 m."""
    camera_fovy: float = setting(35.0, gt=0, lt=180)
    """The overhead camera's vertical field of view (degrees)."""
    segmentation: str = setting("geometric", choices=SEGMENTATION_MODES)
    """The observation's instance segmentation: geometric | render | none (see :data:`SEGMENTATION_MODES`)."""
    physics_timestep: float | None = setting(0.004, gt=0, le=0.02)
    """MuJoCo's timestep (s; None: robosuite's 2 ms). 4 ms: the robots' servos and the suction contacts
    (implicitfast) are stable, and the oracle success rate stays at 100% for both robots."""
    table_rgba: tuple[float, float, float, float] = setting((0.30, 0.32, 0.35, 1.0), length=4, ge=0, le=1)
    """The table top's colour (what the randomization's table shade and tint vary)."""
    table_full_size: tuple[float, float, float] = setting((0.8, 0.8, 0.05), length=3, gt=0, le=5)
    """Full length, width and thickness of the table (m)."""
    table_offset: tuple[float, float, float] = setting((0.0, 0.0, 0.8), length=3, ge=-5, le=5)
    """World position of the centre of the table top (m)."""
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    """Domain randomization of the cell and what perception is told of the camera (group ``randomization``: none |
    standard | shifted)."""
    faults: FaultsConfig = field(default_factory=FaultsConfig)
    """Faults in the cell, drawn per attempt (group ``faults``: none | standard; :mod:`pharmapick.sim.faults`)."""
    codes: Any = setting("auto", choices=CODES_MODES)
    """Each pack carries its GS1 DataMatrix (GTIN, expiry, batch, serial) on its top and bottom faces: auto (on when
    every drug of the catalogue has a GTIN and lots, ``catalogue=generated``), true or false."""

    def validate(self) -> None:
        """Raise a one-line ValueError on a value the cell cannot be built with."""
        lo, hi = CAMERA_SIDE_PX
        if not (lo <= int(self.camera_width) <= hi and lo <= int(self.camera_height) <= hi):
            raise ValueError(f"camera size {self.camera_width}x{self.camera_height} outside {lo}..{hi} px")
        if self.segmentation not in SEGMENTATION_MODES:
            raise ValueError(f"unknown segmentation {self.segmentation!r}; valid: {', '.join(SEGMENTATION_MODES)}")
        if self.codes not in CODES_MODES:
            raise ValueError(f"codes must be auto, true or false, got {self.codes!r}")
