"""The fast update path computes what the plain path computes: same features, losses, targets and gradients.

Each speed-up of the learner (channels-last 1x1 convs with pool-then-ReLU, the encoder reused across DDPG's
three passes, the terminal TD(0) shortcut, the fused soft update, crops pooled when cut) is checked here
against a plain reference on a fixed batch, to 1e-5.
"""

from __future__ import annotations

import contextlib
import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from batches import replay_batch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.objectives import SoftUpdate, ValueEstimators

from pharmapick.agents import NetworkConfig, algo_config, make_agent
from pharmapick.agents.networks import CropEncoder, PointwiseConv
from pharmapick.objectives import FusedSoftUpdate, TerminalTD0Estimator
from pharmapick.perception.regions import extract_candidates

S = 32
OBS = Composite(observation=Unbounded(shape=(4, S, S)))
ACT = Bounded(-1.0, 1.0, shape=(6,))
TOL = {"atol": 1e-5, "rtol": 1e-5}


def _batch(terminated: bool | None = True) -> TensorDict:
    return replay_batch(16, S, terminated)


def _reference_encode(enc: CropEncoder, obs: torch.Tensor) -> torch.Tensor:
    """The paper's block order in plain NCHW torch: 1x1 conv, ReLU, 2x2 max pool; then FC + ReLU."""
    x = obs
    for m in enc.conv:
        if isinstance(m, PointwiseConv):
            x = F.max_pool2d(F.relu(F.conv2d(x, m.weight, m.bias)), 2)
    return enc.fc(x)


@pytest.mark.parametrize("grad", [True, False])
def test_encoder_matches_plain_reference(grad):
    torch.manual_seed(0)
    enc = CropEncoder((4, S, S), NetworkConfig())
    obs = torch.rand(64, 4, S, S) - 0.3  # negative inputs exercise the ReLU/pool ties
    with torch.set_grad_enabled(grad):
        fast, ref = enc(obs), _reference_encode(enc, obs)
    torch.testing.assert_close(fast, ref, **TOL)
    if grad:
        g_fast = torch.autograd.grad(fast.pow(2).sum(), list(enc.parameters()))
        g_ref = torch.autograd.grad(ref.pow(2).sum(), list(enc.parameters()))
        for a, b in zip(g_fast, g_ref, strict=True):
            torch.testing.assert_close(a, b, **TOL)


def _losses_and_grads(agent, batch, reuse: bool):
    encoders = {id(m.encoder): m.encoder for m in (agent.actor.module, agent.critic.module)}.values()
    with contextlib.ExitStack() as stack:
        for encoder in encoders if reuse else []:
            stack.enter_context(encoder.reuse_features())
        out = agent.loss(batch.clone())
    params = [p for p in agent.loss.parameters() if p.requires_grad]
    grads = torch.autograd.grad(out["loss_actor"] + out["loss_value"], params, allow_unused=True)
    return out, grads


@pytest.mark.parametrize("algo", ["ddpg", "self_ddpg"])
@pytest.mark.parametrize("shared", [True, False])
def test_feature_reuse_gives_same_losses_and_gradients(algo, shared):
    torch.manual_seed(0)
    agent = make_agent(algo_config(algo, network=NetworkConfig(shared_encoder=shared)), OBS, ACT)
    batch = _batch()
    fast, g_fast = _losses_and_grads(agent, batch, reuse=True)
    ref, g_ref = _losses_and_grads(agent, batch, reuse=False)
    for key in ("loss_actor", "loss_value", "pred_value", "target_value"):
        torch.testing.assert_close(fast[key], ref[key], **TOL)
    assert sum(g is not None for g in g_ref) > 0
    for a, b in zip(g_fast, g_ref, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            torch.testing.assert_close(a, b, **TOL)


def test_feature_reuse_encodes_once_and_only_inside_the_block():
    torch.manual_seed(0)
    agent = make_agent("self_ddpg", OBS, ACT)
    enc = agent.critic.module.encoder
    calls = []
    original = enc._encode
    enc._encode = lambda obs: calls.append(1) or original(obs)
    batch = _batch()
    with enc.reuse_features():
        agent.loss(batch)
    assert len(calls) == 1  # value loss, actor loss and its critic: one encoding
    agent.loss(batch)
    assert len(calls) == 4  # outside the block: value loss + actor loss's actor and critic (targets skipped)


def test_feature_reuse_holds_its_observations_until_the_block_ends():
    """The cache is keyed by the observation's address: it keeps the observation alive, so a new tensor cannot take
    a freed one's address (and its features) inside the block; the block's end releases it."""
    import weakref

    enc = CropEncoder((4, S, S), NetworkConfig())
    with enc.reuse_features(), torch.no_grad():
        obs = torch.rand(8, 4, S, S)
        ref = weakref.ref(obs)
        first = enc(obs)
        del obs
        assert ref() is not None
        other = torch.rand(8, 4, S, S)
        torch.testing.assert_close(enc(other), enc._encode(other))
        assert not torch.equal(enc(other), first)
    assert ref() is None


def test_learner_batch_and_replay_record_refuse_transitions_that_bootstrap():
    """The zero-crop placeholder is only right when every transition is terminal: a truncated one (done but not
    terminated) or a non-terminal one would bootstrap from a next observation that is not there."""
    from pharmapick.training.replay import learner_batch, replay_record

    truncated = _batch()
    truncated["next", "terminated"][0] = False  # done stays True: a time-limit truncation
    with pytest.raises(RuntimeError, match="one-step episodes"):
        replay_record(truncated)
    with pytest.raises(RuntimeError, match="terminal transitions only"):
        learner_batch(_batch(terminated=None).exclude(("next", "observation")))
    assert learner_batch(_batch().exclude(("next", "observation")))["next", "observation"].stride()[0] == 0


def test_learner_batch_hands_the_encoder_channels_last_crops_it_does_not_copy_again(monkeypatch):
    """The float16 -> float32 copy of a replay sample lays the crops out channels-last, with the same values; the
    encoder then encodes them without a layout copy of its own (its ``contiguous`` returns the input's storage)."""
    from pharmapick.training.replay import learner_batch, replay_record

    raw = replay_record(_batch())
    sample = learner_batch(raw.clone())
    obs = sample["observation"]
    assert obs.dtype == torch.float32 and obs.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(obs, raw["observation"].float(), rtol=0, atol=0)
    enc = CropEncoder((4, S, S), NetworkConfig())
    layer = enc.conv[0]
    seen = []
    monkeypatch.setattr(layer, "forward", lambda x: (seen.append(x.data_ptr()), PointwiseConv.forward(layer, x))[1])
    torch.testing.assert_close(enc(obs), enc(obs.contiguous()), **TOL)  # both layouts, the same features
    assert seen[0] == obs.data_ptr() and seen[1] != obs.data_ptr()


def test_noise_step_inside_the_update_matches_it_before_and_encodes_the_batch_once():
    """self_ddpg's update measures Eq. 11 inside the loss's feature reuse: the same distance, sigma and losses as
    the noise step on its own before the update, and the clean actor costs no encoder pass of its own."""
    agents = []
    for _ in range(2):  # two identical agents (a deep copy's optimisers would not step its loss's parameters)
        torch.manual_seed(0)
        agents.append(make_agent(algo_config("self_ddpg"), OBS, ACT))
    fast, ref = agents
    batches = [_batch() for _ in range(3)]
    for batch in batches:
        ref_noise = ref.adapt_noise(batch.clone())  # the reference: the noise step alone, then the loss
        ref_out = ref.loss(batch.clone())
        ref.step_optimizers(("critic", "actor"), ref_out["loss_actor"] + ref_out["loss_value"])
        ref.target_updater.step()
        metrics = fast.update(batch.clone())
        for key in ("train/sigma", "train/param_noise_distance"):
            torch.testing.assert_close(metrics[key], ref_noise[key], rtol=0, atol=1e-7)
        torch.testing.assert_close(metrics["train/loss_value"], ref_out["loss_value"].detach(), **TOL)
        torch.testing.assert_close(metrics["train/loss_actor"], ref_out["loss_actor"].detach(), **TOL)
    assert fast.noise.sigma == ref.noise.sigma != fast.cfg.noise.param_sigma_init  # sigma moved, identically
    enc = fast.critic.module.encoder
    calls = []
    original = enc._encode
    enc._encode = lambda obs: calls.append(1) or original(obs)
    fast.update(_batch())
    assert len(calls) == 1  # value loss, actor loss, its critic and the clean actor of Eq. 11: one encoding


@pytest.mark.parametrize("terminated", [True, None, False])
def test_terminal_td0_matches_td0_and_skips_targets_only_when_all_terminal(terminated):
    torch.manual_seed(0)
    fast = make_agent(algo_config("ddpg", gamma=0.9), OBS, ACT)
    assert isinstance(fast.loss.value_estimator, TerminalTD0Estimator)
    ref = copy.deepcopy(fast)
    ref.loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9)  # TorchRL's plain TD(0): always bootstraps
    with torch.no_grad():  # targets that differ from the online networks
        for p in fast.loss.target_value_network_params.values(True, True):
            p.add_(0.05)
        for p in ref.loss.target_value_network_params.values(True, True):
            p.add_(0.05)
    calls = []
    target_pass = fast.loss.value_estimator.value_network  # target actor + target critic on s'
    handle = target_pass.register_forward_hook(lambda *a: calls.append(1))
    batch = _batch(terminated=terminated)
    y_fast = fast.loss(batch.clone())["target_value"]
    y_ref = ref.loss(batch.clone())["target_value"]
    handle.remove()
    torch.testing.assert_close(y_fast, y_ref, **TOL)
    if terminated:
        torch.testing.assert_close(y_fast, batch["next", "reward"].squeeze(-1))
    else:
        assert not torch.allclose(y_fast, batch["next", "reward"].squeeze(-1))
    assert (len(calls) == 0) == bool(terminated)


def test_fused_soft_update_matches_torchrl_soft_update():
    agents = []
    for _ in range(2):  # two identical agents (a deepcopy would not keep the shared encoder's target shared)
        torch.manual_seed(0)
        agents.append(make_agent("self_ddpg", OBS, ACT))
    a, b = agents
    assert isinstance(a.target_updater, FusedSoftUpdate)
    fused, plain = FusedSoftUpdate(a.loss, tau=0.1), SoftUpdate(b.loss, tau=0.1)  # both start at target = source
    pa, pb = dict(a.loss.named_parameters()), dict(b.loss.named_parameters())
    for _ in range(3):
        with torch.no_grad():  # move the sources so the targets lag behind them
            for name, p in pa.items():
                noise = torch.randn_like(p)
                p.add_(noise)
                pb[name].add_(noise)
        fused.step()
        plain.step()
    for name in ("target_actor_network_params", "target_value_network_params"):
        ta, tb, src = getattr(a.loss, name), getattr(b.loss, name), getattr(a.loss, name.removeprefix("target_"))
        for key in ta.keys(True, True):
            torch.testing.assert_close(ta.get(key), tb.get(key), rtol=0, atol=1e-6)
        assert any(not torch.allclose(ta.get(k), src.get(k)) for k in ta.keys(True, True))


def test_crops_pooled_when_cut_equal_the_networks_input_pool():
    """perception.crop_pool=2 cuts what network.input_pool=2 would have pooled in every update."""
    rng = np.random.default_rng(0)
    rgb = np.full((96, 96, 3), 40, np.uint8)
    depth = np.full((96, 96), 1.0, np.float32)
    depth[30:66, 20:76] = 0.97  # a 3 cm box
    rgb[30:66, 20:76] = rng.integers(0, 255, (36, 56, 3))
    box = np.array([47.5, 47.5, 56, 36, 0.0])
    full = extract_candidates(rgb, depth, box, spacing_px=10, crop_size=64, pool=1, box_channels=False, table_depth=1.0)
    pooled = extract_candidates(
        rgb, depth, box, spacing_px=10, crop_size=64, pool=2, box_channels=False, table_depth=1.0
    )
    assert len(full) > 4 and pooled.crops.shape == (len(full), 4, 32, 32)
    np.testing.assert_allclose(pooled.boxes, full.boxes)
    torch.manual_seed(0)
    enc64 = CropEncoder((4, 64, 64), NetworkConfig(input_pool=2))
    enc32 = CropEncoder((4, 32, 32), NetworkConfig(input_pool=1))
    with torch.no_grad():
        convs64 = [m for m in enc64.modules() if isinstance(m, (PointwiseConv, torch.nn.Linear))]
        convs32 = [m for m in enc32.modules() if isinstance(m, (PointwiseConv, torch.nn.Linear))]
        for m64, m32 in zip(convs64, convs32, strict=True):
            m32.weight.copy_(m64.weight)
            m32.bias.copy_(m64.bias)
    with torch.no_grad():
        pooled_in = F.max_pool2d(torch.from_numpy(full.crops), 2)
        torch.testing.assert_close(pooled_in, torch.from_numpy(pooled.crops))
        torch.testing.assert_close(enc32(torch.from_numpy(pooled.crops)), enc64(torch.from_numpy(full.crops)), **TOL)


@pytest.mark.parametrize("batch_shape", [(16,), (2, 16)])
def test_encoder_encodes_a_broadcast_crop_once_with_the_gradients_of_its_copies(batch_shape):
    """An expanded (stride-0) batch of one crop is encoded once; features and gradients equal those of the
    materialised copies."""
    torch.manual_seed(0)
    enc = CropEncoder((4, S, S), NetworkConfig())
    crop = torch.rand(4, S, S) - 0.3
    broadcast = crop.expand(*batch_shape, 4, S, S)
    calls = []
    original = enc._encode
    enc._encode = lambda obs: calls.append(obs.shape[:-3].numel()) or original(obs)
    fast = enc(broadcast)
    assert calls == [1]
    ref = enc(broadcast.contiguous())
    assert calls == [1, int(np.prod(batch_shape))]
    torch.testing.assert_close(fast, ref, **TOL)
    weights = torch.rand(*batch_shape, fast.shape[-1])  # a different gradient for every row
    g_fast = torch.autograd.grad((fast * weights).sum(), list(enc.parameters()))
    g_ref = torch.autograd.grad((ref * weights).sum(), list(enc.parameters()))
    for a, b in zip(g_fast, g_ref, strict=True):
        torch.testing.assert_close(a, b, **TOL)


def _twin_agents(algo: str):
    agents = []
    for _ in range(2):  # two identical agents (a deep copy's optimisers would not step its loss's parameters)
        torch.manual_seed(0)
        agents.append(make_agent(algo_config(algo), OBS, ACT))
    return agents


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_learner_batch_placeholder_costs_one_crop_and_learns_what_a_full_one_does(algo):
    """``learner_batch`` puts one zero crop, expanded, where the terminal observation would be. TorchRL's TD3 and
    SAC losses still run their target networks on it, on one crop instead of the batch; every update (losses,
    targets, gradient steps) is the one a materialised zero placeholder gives."""
    from pharmapick.training.replay import learner_batch

    fast, ref = _twin_agents(algo)
    raw = _batch().exclude(("next", "observation"))
    sample = learner_batch(raw.clone())
    placeholder = sample["next", "observation"]
    assert placeholder.shape == sample["observation"].shape and placeholder.stride()[0] == 0
    assert not placeholder.any()
    encoders = {id(m): m for net in (fast.actor, fast.critic) for m in net.modules() if isinstance(m, CropEncoder)}
    calls = []
    for enc in encoders.values():
        original = enc._encode
        enc._encode = lambda obs, original=original: calls.append(obs.shape[:-3].numel()) or original(obs)
    for _ in range(3):
        torch.manual_seed(1)  # the same target-policy noise and action samples for both
        m_fast = fast.update(learner_batch(raw.clone()))
        full = learner_batch(raw.clone())
        full["next", "observation"] = full["next", "observation"].contiguous()
        torch.manual_seed(1)
        m_ref = ref.update(full)
        for key in ("train/loss_value", "train/loss_actor", "train/q_mean"):
            torch.testing.assert_close(m_fast[key], m_ref[key], **TOL)
    assert calls.count(1) >= 3 and set(calls) == {1, 16}  # target actor and both target critics on one crop
    for a, b in zip(fast.loss.parameters(), ref.loss.parameters(), strict=True):
        torch.testing.assert_close(a, b, **TOL)


def test_sac_critics_encode_the_batch_once_per_update():
    """SACLoss runs both critics on the batch in the value loss, and again with detached parameters in the actor
    loss; with the feature reuse the second time costs no encoding, and the update is unchanged."""
    from pharmapick.training.replay import learner_batch

    fast, ref = _twin_agents("sac")
    raw = _batch().exclude(("next", "observation"))
    for _ in range(2):
        torch.manual_seed(1)
        m_fast = fast.update(learner_batch(raw.clone()))
        torch.manual_seed(1)
        with torch.no_grad():
            q_ref = ref.q_value(raw)  # the reference: no reuse, the first critic before the step
        out = ref.loss(learner_batch(raw.clone()))
        ref.step_optimizers(("critic", "actor", "alpha"), out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"])
        ref.target_updater.step()
        torch.testing.assert_close(m_fast["train/loss_value"], out["loss_qvalue"].detach(), **TOL)
        torch.testing.assert_close(m_fast["train/loss_actor"], out["loss_actor"].detach(), **TOL)
        torch.testing.assert_close(m_fast["train/q_mean"], q_ref.mean(), **TOL)
    for a, b in zip(fast.loss.parameters(), ref.loss.parameters(), strict=True):
        torch.testing.assert_close(a, b, **TOL)
    critic_encoders = {id(m): m for m in fast.critic.modules() if isinstance(m, CropEncoder)}
    calls = []
    for enc in critic_encoders.values():
        original = enc._encode
        enc._encode = lambda obs, original=original: calls.append(obs.shape[:-3].numel()) or original(obs)
    fast.update(learner_batch(raw.clone()))
    assert calls.count(16) == 2  # each critic's encoder once on the batch (the targets on the one-crop placeholder)
