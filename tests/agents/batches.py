"""Replay batches for the agent tests: random crops and actions, rewards in {+1, -1}, one-step episodes by default."""

from __future__ import annotations

import torch
from tensordict import TensorDict


def replay_batch(b: int, size: int, terminated: bool | None = True, seed: int = 1) -> TensorDict:
    """``b`` transitions of 4 x size x size crops; ``terminated`` None: every other transition bootstraps."""
    g = torch.Generator().manual_seed(seed)
    if terminated is None:
        flags = (torch.arange(b) % 2 == 0).reshape(b, 1)
    else:
        flags = torch.full((b, 1), terminated, dtype=torch.bool)
    return TensorDict(
        {
            "observation": torch.rand(b, 4, size, size, generator=g),
            "action": torch.rand(b, 6, generator=g) * 2 - 1,
            ("next", "observation"): torch.rand(b, 4, size, size, generator=g),
            ("next", "reward"): torch.where(torch.rand(b, 1, generator=g) > 0.5, 1.0, -1.0),
            ("next", "done"): flags.clone(),
            ("next", "terminated"): flags.clone(),
        },
        [b],
    )
