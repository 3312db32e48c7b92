"""Acting on a chosen candidate: its crop becomes the ``observation`` and its box the ``candidate_box`` the action
mapping reads.

Which candidate is chosen is decided elsewhere: by the critic at evaluation (argmax Q(c_k, mu(c_k)),
:class:`~pharmapick.agents.candidate_choice.CandidateSelector`), or by the caller (the Gymnasium env, diagnose).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

__all__ = ["apply_selection"]


def apply_selection(td: TensorDictBase, index: torch.Tensor) -> TensorDictBase:
    """Make candidate ``index [...]`` the chosen one (observation, candidate_box, candidate_index)."""
    idx = index.to(torch.long).reshape(*td.batch_size, 1)
    crops = td.get("candidates")
    gather = idx.reshape(*idx.shape, 1, 1, 1).expand(*idx.shape, *crops.shape[-3:])
    td.set("observation", torch.take_along_dim(crops, gather, dim=-4).squeeze(-4))
    boxes = td.get("candidate_boxes")
    td.set(
        "candidate_box",
        torch.take_along_dim(boxes, idx.unsqueeze(-1).expand(*idx.shape, 5), dim=-2).squeeze(-2),
    )
    td.set("candidate_index", idx)
    return td
