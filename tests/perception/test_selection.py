"""Acting on a chosen candidate: its crop and box replace the observation and candidate_box."""

import torch
from tensordict import TensorDict

from pharmapick.perception.selection import apply_selection


def test_apply_selection_rewrites_observation():
    k = 5
    td = TensorDict(
        candidates=torch.arange(2 * k, dtype=torch.float32).reshape(2, k, 1, 1, 1).expand(2, k, 4, 3, 3).clone(),
        candidate_boxes=torch.arange(2 * k * 5, dtype=torch.float32).reshape(2, k, 5),
        batch_size=[2],
    )
    apply_selection(td, torch.tensor([3, 1]))
    assert td["observation"].shape == (2, 4, 3, 3)
    assert td["observation"][0].unique().tolist() == [3.0] and td["observation"][1].unique().tolist() == [6.0]
    assert torch.equal(td["candidate_box"][1], td["candidate_boxes"][1, 1])
    assert td["candidate_index"].tolist() == [[3], [1]]
