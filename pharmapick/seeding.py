"""One seed drives everything: child seeds come from numpy's SeedSequence, never seed + i."""

from __future__ import annotations

import numpy as np


def child_seeds(seed: int | None, n: int) -> list[int]:
    """n independent child seeds of `seed` (fresh entropy when seed is None)."""
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(n)]
