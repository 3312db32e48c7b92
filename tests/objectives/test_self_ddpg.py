"""SelfDDPGLoss: gradient isolation, the shared-encoder rule, targets and soft updates (model: TorchRL's
test_ddpg)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.objectives import DDPGLoss, SoftUpdate, ValueEstimators

from pharmapick.agents.networks import NetworkConfig, make_actor, make_critic, make_encoder
from pharmapick.objectives.self_ddpg import SelfDDPGLoss

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

S = 16
OBS = Composite(observation=Unbounded(shape=(4, S, S)))
ACT = Bounded(-1.0, 1.0, shape=(6,))
CFG = NetworkConfig(conv_channels=(4, 8))


def _nets(shared: bool = True):
    torch.manual_seed(0)
    enc = make_encoder(CFG, OBS) if shared else None
    return make_actor(CFG, OBS, ACT, enc), make_critic(CFG, OBS, ACT, enc)


def _batch(b: int = 8, terminated: bool = True) -> TensorDict:
    g = torch.Generator().manual_seed(1)
    flags = torch.full((b, 1), terminated, dtype=torch.bool)
    return TensorDict(
        {
            "observation": torch.rand(b, 4, S, S, generator=g),
            "action": torch.rand(b, 6, generator=g) * 2 - 1,
            ("next", "observation"): torch.rand(b, 4, S, S, generator=g),
            ("next", "reward"): torch.where(torch.rand(b, 1, generator=g) > 0.5, 1.0, -1.0),
            ("next", "done"): flags.clone(),
            ("next", "terminated"): flags.clone(),
        },
        [b],
    )


def _grads(module: torch.nn.Module, part: str) -> dict[str, float]:
    """Sum |grad| per parameter whose name contains ``part`` (0 for None)."""
    return {
        n: (0.0 if p.grad is None else float(p.grad.abs().sum())) for n, p in module.named_parameters() if part in n
    }


def _backward(loss_module, which: str) -> None:
    out = loss_module(_batch())
    out[which].backward()


def test_shared_keys_are_the_encoder():
    actor, critic = _nets()
    loss = SelfDDPGLoss(actor, critic)
    assert loss.shared_keys and all("encoder" in ".".join(k) for k in loss.shared_keys)
    n_enc = sum(1 for n, _ in actor.named_parameters() if "encoder" in n)
    assert len(loss.shared_keys) == n_enc


def test_actor_loss_reaches_actor_head_only():
    actor, critic = _nets()
    _backward(SelfDDPGLoss(actor, critic), "loss_actor")
    assert all(v > 0 for v in _grads(actor, "head").values())
    assert all(v == 0 for v in _grads(actor, "encoder").values()), "rule: actor loss must not train the encoder"
    for part in ("feature_stream", "action_stream", "merge"):
        assert all(v == 0 for v in _grads(critic, part).values()), part


def test_value_loss_reaches_critic_and_encoder_not_actor_head():
    actor, critic = _nets()
    _backward(SelfDDPGLoss(actor, critic), "loss_value")
    assert all(v == 0 for v in _grads(actor, "head").values())
    assert sum(_grads(critic, "encoder").values()) > 0, "rule: the TD loss trains the shared encoder"
    for part in ("feature_stream", "merge"):
        assert all(v > 0 for v in _grads(critic, part).values()), part


@pytest.mark.parametrize("loss_cls", ["ddpg", "self_ddpg_actor_grad"])
def test_plain_ddpg_actor_loss_reaches_shared_encoder(loss_cls):
    """Contrast: TorchRL's DDPGLoss (separate_losses=False) lets the actor loss into a shared encoder."""
    actor, critic = _nets()
    loss = DDPGLoss(actor, critic) if loss_cls == "ddpg" else SelfDDPGLoss(actor, critic, actor_encoder_grad=True)
    _backward(loss, "loss_actor")
    assert sum(_grads(actor, "encoder").values()) > 0
    assert all(v == 0 for v in _grads(critic, "merge").values())


def test_self_ddpg_actor_loss_value_matches_ddpg():
    """Detaching the encoder changes gradients only, not the loss value."""
    actor, critic = _nets()
    a = SelfDDPGLoss(actor, critic)(_batch())
    b = DDPGLoss(actor, critic)(_batch())
    torch.testing.assert_close(a["loss_actor"], b["loss_actor"])
    torch.testing.assert_close(a["loss_value"], b["loss_value"])


def test_separate_losses_is_rejected():
    actor, critic = _nets()
    with pytest.raises(ValueError, match="separate_losses"):
        SelfDDPGLoss(actor, critic, separate_losses=True)


def test_separate_encoders_have_no_shared_keys():
    actor, critic = _nets(shared=False)
    assert SelfDDPGLoss(actor, critic).shared_keys == []


def test_target_is_reward_for_one_step_episodes():
    actor, critic = _nets()
    loss = SelfDDPGLoss(actor, critic, delay_actor=True)
    batch = _batch(terminated=True)
    out = loss(batch)
    torch.testing.assert_close(out["target_value"], batch["next", "reward"].squeeze(-1))


def test_target_bootstraps_with_target_networks_when_not_terminated():
    """T > 1: y = r + gamma * Q'(s', mu'(s')) with the target actor and critic."""
    actor, critic = _nets()
    loss = SelfDDPGLoss(actor, critic, delay_actor=True)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9)
    updater = SoftUpdate(loss, tau=0.5)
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
    del updater


def test_soft_update_moves_targets_by_tau_exactly():
    actor, critic = _nets()
    loss = SelfDDPGLoss(actor, critic, delay_actor=True)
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
