"""Candidate scoring: one batched forward pass, argmax of Q over valid candidates, -inf for invalid ones."""

import torch
from tensordict import TensorDict

from pharmapick.perception.selection import apply_selection, score_candidates


class CountingNets:
    """actor: the crop's mean per channel; critic: Q = first crop pixel of channel 0 + sum of the action."""

    def __init__(self):
        self.actor_calls = 0
        self.critic_calls = 0

    def actor(self, crops):
        self.actor_calls += 1
        return torch.zeros(crops.shape[0], 6)

    def critic(self, crops, actions):
        self.critic_calls += 1
        return crops[:, 0, 0, 0].unsqueeze(-1) + actions.sum(-1, keepdim=True)


def crops_with_q(q):
    c = torch.zeros(*q.shape, 4, 8, 8)
    c[..., 0, 0, 0] = q
    return c


def test_picks_argmax_of_q_in_one_pass():
    nets = CountingNets()
    q = torch.tensor([0.1, 0.9, 0.5, 2.0])
    mask = torch.tensor([True, True, True, False])  # the best one is padding
    best, values = score_candidates(nets.actor, nets.critic, crops_with_q(q), mask)
    assert int(best) == 1
    assert torch.allclose(values[:3], q[:3]) and values[3] == float("-inf")
    assert nets.actor_calls == 1 and nets.critic_calls == 1


def test_batched_and_all_invalid():
    nets = CountingNets()
    q = torch.tensor([[0.3, 0.1, 0.2], [0.0, 0.5, 0.7]])
    mask = torch.tensor([[True, True, True], [False, False, False]])
    best, values = score_candidates(nets.actor, nets.critic, crops_with_q(q), mask)
    assert best.tolist() == [0, 0]
    assert torch.isinf(values[1]).all()
    assert nets.critic_calls == 1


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
