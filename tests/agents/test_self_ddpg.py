"""self_ddpg: the shared-encoder rule (the TD loss alone trains the shared encoder), targets and soft updates
(model: TorchRL's test_ddpg)."""

from __future__ import annotations

import pytest
import torch
from batches import replay_batch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.objectives import DDPGLoss, SoftUpdate

from pharmapick.agents import NetworkConfig, algo_config, make_agent

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

S = 16
OBS = Composite(observation=Unbounded(shape=(4, S, S)))
ACT = Bounded(-1.0, 1.0, shape=(6,))


def _agent(algo: str = "self_ddpg", shared: bool = True, gamma: float = 0.99, **fields):
    torch.manual_seed(0)
    net = NetworkConfig(conv_channels=(4, 8), shared_encoder=shared)
    return make_agent(algo_config(algo, network=net, gamma=gamma, **fields), OBS, ACT)


def _batch(terminated: bool = True) -> TensorDict:
    return replay_batch(8, S, terminated)


def _grads(module: torch.nn.Module, part: str) -> dict[str, float]:
    """Sum |grad| per parameter whose name contains ``part`` (0 for None)."""
    return {
        n: (0.0 if p.grad is None else float(p.grad.abs().sum())) for n, p in module.named_parameters() if part in n
    }


def _backward(agent, which: str) -> None:
    out = agent.loss(_batch())
    out[which].backward()


def test_only_the_self_ddpg_actor_detaches_a_shared_encoder():
    assert _agent().actor.module.detach_features
    assert not _agent(actor_encoder_grad=True).actor.module.detach_features
    assert not _agent(shared=False).actor.module.detach_features, "an unshared actor encoder trains on the actor loss"
    assert not _agent("ddpg").actor.module.detach_features
    assert isinstance(_agent().loss, DDPGLoss) and _agent().shared_encoder


def test_actor_loss_reaches_actor_head_only():
    agent = _agent()
    _backward(agent, "loss_actor")
    assert all(v > 0 for v in _grads(agent.actor, "head").values())
    assert all(v == 0 for v in _grads(agent.actor, "encoder").values()), "rule: actor loss must not train the encoder"
    for part in ("feature_stream", "action_stream", "merge"):
        assert all(v == 0 for v in _grads(agent.critic, part).values()), part


def test_value_loss_reaches_critic_and_encoder_not_actor_head():
    agent = _agent()
    _backward(agent, "loss_value")
    assert all(v == 0 for v in _grads(agent.actor, "head").values())
    assert sum(_grads(agent.critic, "encoder").values()) > 0, "rule: the TD loss trains the shared encoder"
    for part in ("feature_stream", "merge"):
        assert all(v > 0 for v in _grads(agent.critic, part).values()), part


@pytest.mark.parametrize("variant", ["ddpg", "self_ddpg_actor_grad"])
def test_plain_ddpg_actor_loss_reaches_shared_encoder(variant):
    """Contrast: plain DDPG (and self_ddpg with actor_encoder_grad) lets the actor loss into a shared encoder."""
    agent = _agent("ddpg") if variant == "ddpg" else _agent(actor_encoder_grad=True)
    _backward(agent, "loss_actor")
    assert sum(_grads(agent.actor, "encoder").values()) > 0
    assert all(v == 0 for v in _grads(agent.critic, "merge").values())


def test_unshared_actor_encoder_trains_on_the_actor_loss():
    agent = _agent(shared=False)
    _backward(agent, "loss_actor")
    assert sum(_grads(agent.actor, "encoder").values()) > 0
    assert all(v == 0 for v in _grads(agent.critic, "encoder").values())


def test_self_ddpg_losses_equal_ddpg_losses():
    """Detaching the encoder changes gradients only, not the loss values."""
    a, b = _agent().loss(_batch()), _agent("ddpg").loss(_batch())
    torch.testing.assert_close(a["loss_actor"], b["loss_actor"])
    torch.testing.assert_close(a["loss_value"], b["loss_value"])


def test_target_is_reward_for_one_step_episodes():
    batch = _batch(terminated=True)
    out = _agent().loss(batch)
    torch.testing.assert_close(out["target_value"], batch["next", "reward"].squeeze(-1))


def test_target_bootstraps_with_target_networks_when_not_terminated():
    """T > 1: y = r + gamma * Q'(s', mu'(s')) with the target actor and critic."""
    agent = _agent(gamma=0.9)
    loss, actor, critic = agent.loss, agent.actor, agent.critic
    with torch.no_grad():  # make targets differ from the online nets
        for p in loss.actor_network_params.values(True, True):
            p.add_(0.01)
    batch = _batch(terminated=False)
    out = loss(batch)
    nxt = batch["next"].select("observation").copy()
    with torch.no_grad():
        with loss.target_actor_network_params.to_module(actor):
            nxt = actor(nxt)
        with loss.target_value_network_params.to_module(critic):
            q_next = critic(nxt)["state_action_value"].squeeze(-1)
    expected = batch["next", "reward"].squeeze(-1) + 0.9 * q_next
    torch.testing.assert_close(out["target_value"], expected)


def test_soft_update_moves_targets_by_tau_exactly():
    loss = _agent().loss
    tau = 0.1
    updater = SoftUpdate(loss, tau=tau)
    with torch.no_grad():
        for p in loss.parameters():
            p.add_(torch.randn_like(p))
    pairs = [
        (loss.actor_network_params, loss.target_actor_network_params),
        (loss.value_network_params, loss.target_value_network_params),
    ]
    before = [(src.detach().clone(), tgt.detach().clone()) for src, tgt in pairs]
    updater.step()
    for (_, tgt), (src0, tgt0) in zip(pairs, before, strict=True):
        for key in src0.keys(True, True):
            expected = tau * src0.get(key) + (1 - tau) * tgt0.get(key)
            torch.testing.assert_close(tgt.get(key), expected, rtol=0, atol=1e-6)
