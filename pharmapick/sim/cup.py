"""The suction cup's seal figures, free of MuJoCo so that perception and deployment read the same rule as the
simulator (:class:`~pharmapick.sim.suction.SuctionCup` takes them from here)."""

from __future__ import annotations

import numpy as np

SEAL_GAP_M = 0.002
"""A pad seals when it is this close to a face (m) ..."""
SEAL_NORMAL = 0.9
"""... whose normal is within ~25.8 degrees of the cup's axis (its cosine: the lip's own give; a bellows head,
``criteria.bellows_deg``, tilts the axis itself)."""


def max_lean_deg(bellows_deg: float = 0.0) -> float:
    """How far from level a face may lean and still take the cup (degrees): the seal's own tolerance
    (:data:`SEAL_NORMAL`, ~25.8 degrees) plus how far the cup head tilts to meet it (``bellows_deg``)."""
    return float(np.degrees(np.arccos(SEAL_NORMAL))) + bellows_deg
