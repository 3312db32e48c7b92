"""Networks: shapes, ranges, configurable crop size, Xavier init, encoder sharing, candidate selection, refinement."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded

from pharmapick.agents import CandidateSelector, algo_config, make_agent, make_candidate_selector
from pharmapick.agents.networks import (
    MaxPool2x2,
    NetworkConfig,
    PointwiseConv,
    make_actor,
    make_critic,
    make_encoder,
    make_sac_actor,
)

ACT = Bounded(-1.0, 1.0, shape=(6,))


def _obs_spec(c: int = 4, s: int = 16) -> Composite:
    return Composite(observation=Unbounded(shape=(c, s, s)))


def test_fast_layers_match_torch_reference():
    x = torch.randn(3, 5, 9, 9)
    conv = PointwiseConv(5, 7)
    torch.testing.assert_close(conv(x), torch.nn.functional.conv2d(x, conv.weight, conv.bias), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(MaxPool2x2()(x), torch.nn.functional.max_pool2d(x, 2))


@pytest.mark.parametrize(("c", "s"), [(4, 16), (3, 32), (4, 64)])
def test_actor_and_critic_shapes_with_batch_dims(c, s):
    cfg = NetworkConfig(conv_channels=(4, 8))
    spec = _obs_spec(c, s)
    enc = make_encoder(cfg, spec)
    actor, critic = make_actor(cfg, spec, ACT, enc), make_critic(cfg, spec, ACT, enc)
    td = TensorDict(observation=torch.rand(2, 3, c, s, s) * 10, batch_size=[2, 3])
    actor(td)
    critic(td)
    assert td["action"].shape == (2, 3, 6) and td["action"].abs().max() <= 1
    assert td["state_action_value"].shape == (2, 3, 1)


def test_xavier_init_and_zero_bias():
    cfg = NetworkConfig(conv_channels=(4, 8))
    critic = make_critic(cfg, _obs_spec(), ACT)
    lin = critic.module.merge[0]
    bound = (6 / (lin.in_features + lin.out_features)) ** 0.5
    assert lin.weight.abs().max() <= bound and torch.count_nonzero(lin.bias) == 0


def test_encoder_shared_by_default_and_separable():
    for shared in (True, False):
        agent = make_agent(algo_config("ddpg", network=NetworkConfig(shared_encoder=shared)), _obs_spec(), ACT)
        same = agent.actor.module.encoder is agent.critic.module.encoder
        assert same is shared and agent.shared_encoder is shared


def test_sac_actor_samples_in_bounds():
    actor = make_sac_actor(NetworkConfig(conv_channels=(4,)), _obs_spec(), ACT)
    out = actor(TensorDict(observation=torch.rand(5, 4, 16, 16), batch_size=[5]))
    assert out["action"].shape == (5, 6) and out["action"].abs().max() <= 1


def test_too_small_crop_raises():
    with pytest.raises(ValueError, match="too small"):
        make_encoder(NetworkConfig(conv_channels=(4, 4, 4, 4, 4)), _obs_spec(s=8))


def test_candidate_selector_picks_best_valid_candidate():
    scores = torch.tensor([[0.1, 0.9, 0.5], [0.7, 0.2, 0.3]])

    def score(obs):  # candidate k of row b is tagged with its id in pixel (0, 0, 0)
        return scores.flatten()[obs[..., 0, 0, 0].long().flatten()].reshape(obs.shape[:-3])

    cand = torch.zeros(2, 3, 4, 8, 8)
    cand[..., 0, 0, 0] = torch.arange(6, dtype=torch.float32).reshape(2, 3)
    mask = torch.tensor([[True, False, True], [True, True, True]])
    td = CandidateSelector(score)(TensorDict(candidates=cand, candidate_mask=mask, batch_size=[2]))
    assert td["candidate_index"].tolist() == [2, 0]
    assert torch.equal(td["observation"][0], cand[0, 2]) and torch.equal(td["observation"][1], cand[1, 0])


@pytest.mark.parametrize("algo", ["self_ddpg", "td3"])
def test_agent_selector_matches_q_of_actor(algo):
    """The shared fast path and the generic path both score by Q(c, mu(c))."""
    agent = make_agent(algo_config(algo, network=NetworkConfig(conv_channels=(4, 8))), _obs_spec(), ACT)
    sel = make_candidate_selector(agent)
    cand = torch.rand(2, 5, 4, 16, 16)
    td = sel(TensorDict(candidates=cand, candidate_mask=torch.ones(2, 5, dtype=torch.bool), batch_size=[2]))
    with torch.no_grad():
        q = sel.score(cand)
        flat = agent.actor(TensorDict(observation=cand, batch_size=[2, 5]))
        reference = agent.q_value(flat)
    assert q.shape == (2, 5)
    torch.testing.assert_close(q, reference)
    assert td["candidate_index"].tolist() == q.argmax(-1).tolist()


def test_critic_refinement_never_lowers_q_and_is_deterministic():
    from pharmapick.agents.candidate_choice import CriticRefinement

    torch.manual_seed(0)
    agent = make_agent(algo_config("self_ddpg", network=NetworkConfig(conv_channels=(4, 8))), _obs_spec(), ACT)
    td = TensorDict(observation=torch.rand(5, 4, 16, 16), batch_size=[5])
    agent.actor(td)
    mu = td["action"].clone()
    refine = CriticRefinement(agent, samples=16, sigma=0.2)
    a = refine(td.clone())
    b = refine(td.clone())
    torch.testing.assert_close(a["action"], b["action"])
    q_mu = agent.q_value(TensorDict(observation=td["observation"], action=mu, batch_size=[5]))
    q_ref = agent.q_value(a.select("observation", "action"))
    assert (q_ref >= q_mu - 1e-6).all() and a["action"].abs().max() <= 1
    torch.testing.assert_close(a["action_value"], q_ref)
    assert not torch.equal(a["action"], mu)  # 16 samples with sigma 0.2 find a better action for some row
