"""Choosing among candidates: score every candidate with Q(s_k, mu(s_k)) in one batched pass, take the argmax.

This is the paper's "highest scoring predicted grasping rectangle" at inference time. ``actor`` and ``critic``
are plain torch callables (``nn.Module`` or functions) so any network architecture plugs in:
``actor(crops [N, C, S, S]) -> actions [N, A]`` and ``critic(crops, actions) -> q [N, 1]`` (or ``[N]``).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase

__all__ = ["apply_selection", "score_candidates"]

Actor = Callable[[torch.Tensor], torch.Tensor]
Critic = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


@torch.no_grad()
def score_candidates(
    actor: Actor, critic: Critic, crops: torch.Tensor, mask: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Best index ``[...]`` and Q-values ``[..., K]`` for crops ``[..., K, C, S, S]`` and mask ``[..., K]``.

    Only valid candidates go through the networks (one forward pass for all of them, across the batch);
    invalid ones get ``-inf``. With no valid candidate the index is 0 and every Q-value is ``-inf``.
    """
    lead = crops.shape[:-3]
    flat = crops.reshape(-1, *crops.shape[-3:])
    m = mask.reshape(-1).to(torch.bool)
    q = torch.full((flat.shape[0],), float("-inf"), dtype=torch.float32, device=crops.device)
    if m.any():
        valid = flat[m]
        q_valid = critic(valid, actor(valid)).reshape(-1)
        q[m] = q_valid.to(q.dtype)
    q = q.reshape(lead)
    return q.argmax(dim=-1), q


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
