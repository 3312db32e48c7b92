"""The suction cup's seal figures, free of MuJoCo so that perception and deployment read the same rule as the
simulator (:class:`~pharmapick.sim.suction.SuctionCup` takes them from here)."""

from __future__ import annotations

SEAL_GAP_M = 0.002
"""A pad seals when it is this close to a face (m) ..."""
SEAL_NORMAL = 0.9
"""... whose normal is within ~25.8 degrees of the cup axis (the cosine: the bellows' compliance)."""
