"""InferencePolicy: the evaluation view acts on the best candidate of the planner's view, in the averaged weights,
and the exported networks compute what it scores."""

from __future__ import annotations

import copy
import dataclasses

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pharmapick.agents import InferencePolicy, algo_config, make_agent
from pharmapick.agents.networks import NetworkConfig

NET = NetworkConfig(conv_channels=(4, 8))


def _agent(algo: str = "self_ddpg", **fields):
    torch.manual_seed(0)
    spec = Composite(observation=Unbounded(shape=(4, 16, 16)))
    agent = make_agent(algo_config(algo, network=NET, **fields), spec, Bounded(-1.0, 1.0, shape=(6,)))
    with torch.no_grad():  # online weights away from the targets, so the two kinds of weights differ
        for p in agent.loss.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return agent


def _frames(b: int = 3, k: int = 5) -> TensorDict:
    g = torch.Generator().manual_seed(1)
    mask = torch.ones(b, k, dtype=torch.bool)
    mask[0, 1:3] = False
    return TensorDict(
        candidates=torch.rand(b, k, 4, 16, 16, generator=g),
        candidate_mask=mask,
        candidate_boxes=torch.rand(b, k, 5, generator=g) * 100,
        batch_size=[b],
    )


@pytest.mark.parametrize("refine", [0, 16])
def test_evaluation_acts_on_the_best_scored_candidate(refine):
    """The env-facing view (one frame at a time, as the evaluation env steps) picks argmax Q of the planner-facing
    view over valid candidates, acts with its action there and hands the action mapping that candidate's box."""
    policy = InferencePolicy(_agent(refine_samples=refine))
    frames = _frames()
    for td in frames.unbind(0):
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            out = policy(td.clone())
        actions, q = policy.score(td["candidates"])
        best = int(q.masked_fill(~td["candidate_mask"], float("-inf")).argmax())
        assert int(out["candidate_index"]) == best
        torch.testing.assert_close(out["candidate_box"], td["candidate_boxes"][best], rtol=0, atol=0)
        torch.testing.assert_close(out["observation"], td["candidates"][best], rtol=0, atol=0)
        torch.testing.assert_close(out["action"], actions[best], rtol=1e-5, atol=1e-5)
    assert set(policy.in_keys) == {"candidates", "candidate_mask", "candidate_boxes"}


def test_it_acts_with_the_eval_networks_and_restores_the_online_weights():
    """target: the Polyak averages for the call, the online weights back after it; online: the online weights."""
    agent = _agent()
    assert agent.eval_networks == "target"
    policy = InferencePolicy(agent)
    online = TensorDict.from_module(agent.actor).clone()
    manual = copy.deepcopy(agent.actor)
    with torch.no_grad():
        TensorDict.from_module(manual).update_(agent.loss.target_actor_network_params.detach())
    crops = _frames()["candidates"][0]
    actions, _ = policy.score(crops)
    with torch.no_grad():
        torch.testing.assert_close(actions, manual(TensorDict(observation=crops, batch_size=[5]))["action"])
        assert not torch.allclose(actions, agent.actor(TensorDict(observation=crops, batch_size=[5]))["action"])
    restored = TensorDict.from_module(agent.actor)
    for key in online.keys(True, True):
        torch.testing.assert_close(restored.get(key), online.get(key), rtol=0, atol=0)
    online = _agent(eval_networks="online")
    with torch.no_grad():
        reference = online.actor(TensorDict(observation=crops, batch_size=[5]))["action"]
    torch.testing.assert_close(InferencePolicy(online).score(crops)[0], reference)


@pytest.mark.parametrize("algo", ["self_ddpg", "td3", "sac"])
def test_acting_networks_compute_what_it_scores(algo):
    """The standalone copy the export traces: the same actions and Q as the policy (td3/sac: the loss's trained
    first critic; sac: the TanhNormal's deterministic action), and unchanged by later training."""
    agent = _agent(algo)
    policy = InferencePolicy(agent)
    networks = policy.acting_networks()
    crops = _frames()["candidates"][1]
    with torch.no_grad():
        a, q = networks(crops)
    ref_a, ref_q = policy.score(crops)
    torch.testing.assert_close(a, ref_a, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(q, ref_q, rtol=1e-5, atol=1e-5)
    with torch.no_grad():
        for p in agent.loss.parameters():
            p.add_(1.0)
        torch.testing.assert_close(networks(crops)[1], q, rtol=0, atol=0)  # a copy: training moves on without it


def test_from_state_is_the_trained_agents_policy():
    """Rebuilt from a checkpoint's config node and agent state, it scores exactly as the agent's own."""
    agent = _agent("td3")
    node = dataclasses.asdict(agent.cfg)
    rebuilt = InferencePolicy.from_state(node, agent.state_dict(), (4, 16, 16))
    crops = _frames()["candidates"][2]
    for x, y in zip(rebuilt.score(crops), InferencePolicy(agent).score(crops), strict=True):
        torch.testing.assert_close(x, y, rtol=0, atol=0)
    assert rebuilt.eval_networks == agent.eval_networks == "online"
    assert rebuilt.agent.name == "td3" and rebuilt.device == torch.device("cpu")
