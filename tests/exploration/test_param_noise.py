"""AdaptiveParameterNoise: Eq. 10-12 behaviour, LayerNorm exclusion, evaluation, resampling and state."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pharmapick.agents.networks import NetworkConfig, make_actor
from pharmapick.exploration.noise import NoiseConfig, make_noise
from pharmapick.exploration.param_noise import (
    AdaptiveParameterNoise,
    ParameterNoisePolicy,
    unperturbed_parameter_names,
)

S = 16
OBS = Composite(observation=Unbounded(shape=(4, S, S)))
ACT = Bounded(-1.0, 1.0, shape=(6,))


def _actor(layer_norm: bool = True):
    torch.manual_seed(0)
    return make_actor(NetworkConfig(conv_channels=(4, 8), actor_layer_norm=layer_norm), OBS, ACT)


def _noise(actor, **changes) -> AdaptiveParameterNoise:
    """The module as training builds it: NoiseConfig's values, with ``changes`` to its fields."""
    return make_noise("adaptive_param", NoiseConfig(**changes), actor, ACT)


def _obs(b: int = 32, is_init: bool | None = None) -> TensorDict:
    td = TensorDict(observation=torch.rand(b, 4, S, S, generator=torch.Generator().manual_seed(3)), batch_size=[b])
    if is_init is not None:
        td["is_init"] = torch.full((b, 1), is_init)
    return td


def _perturbed_flat(noise: AdaptiveParameterNoise) -> torch.Tensor:
    return torch.cat([p.flatten() for p in noise.perturbed_actor.parameters()]).clone()


def test_adaptation_reproduces_hand_computed_sequence():
    noise = _noise(
        _actor(),
        param_sigma_init=0.1,
        param_target_std=0.2,
        param_alpha=1.01,
        param_sigma_min=0.05,
        param_sigma_max=0.102,
    )
    distances = [0.1, 0.3, 0.1, 0.1, 0.5, 0.2]
    # d < delta -> *1.01, else /1.01; d == delta shrinks; clipped to [0.05, 0.102].
    expected = [0.101, 0.1, 0.101, 0.102, 0.102 / 1.01, 0.102 / 1.01**2]
    got = [noise.adapt(d) for d in distances]
    assert got == pytest.approx(expected, rel=1e-12)
    assert noise.sigma == pytest.approx(expected[-1])
    low = _noise(_actor(), param_sigma_init=0.05, param_sigma_min=0.05)
    assert low.adapt(1.0) == 0.05


def test_layernorm_parameters_are_never_perturbed():
    actor = _actor(layer_norm=True)
    frozen = unperturbed_parameter_names(actor)
    assert frozen and all("net.1." in n for n in frozen)  # the head's LayerNorm (Linear, LayerNorm, ReLU, ...)
    noise = _noise(actor, param_sigma_init=0.5, param_sigma_max=1.0, seed=0)
    for _ in range(3):
        noise.resample()
        clean = dict(actor.named_parameters())
        for name, p in noise.perturbed_actor.named_parameters():
            if name in frozen:
                assert torch.equal(p, clean[name]), name
            else:
                assert not torch.equal(p, clean[name]), name


def test_distance_grows_with_sigma():
    actor = _actor()
    ds = []
    for sigma in (0.001, 0.01, 0.1):
        noise = _noise(actor, param_sigma_init=sigma, param_sigma_min=1e-4, seed=0)
        ds.append(sum(noise.distance(_obs()) for _ in range(3)) / 3)
    assert ds[0] < ds[1] < ds[2], ds
    assert ds[0] > 0


def test_distance_is_rms_action_difference():
    actor = _actor()
    noise = _noise(actor, param_sigma_init=0.05, seed=7)
    state = noise._generator.get_state()
    d = noise.distance(_obs())
    noise._generator.set_state(state)  # replay the same probe perturbation by hand
    noise.resample()
    with torch.no_grad():
        a = actor(_obs())["action"]
        a_tilde = noise.perturbed_actor(_obs())["action"]
    assert d == pytest.approx(float((a - a_tilde).pow(2).mean().sqrt()), rel=1e-5)
    assert float(noise.last_distance) == pytest.approx(d)


@pytest.mark.parametrize("policy_class", [TensorDictSequential, ParameterNoisePolicy])
def test_deterministic_evaluation_uses_clean_actor(policy_class):
    actor = _actor()
    policy = policy_class(actor, _noise(actor, param_sigma_init=0.1, seed=0))
    with torch.no_grad():
        clean = actor(_obs())["action"]
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            a1 = policy(_obs(is_init=True))["action"]
            a2 = policy(_obs(is_init=True))["action"]
        with set_exploration_type(ExplorationType.RANDOM):
            a3 = policy(_obs(is_init=True))["action"]
    assert torch.equal(a1, clean) and torch.equal(a2, clean)
    assert not torch.allclose(a3, clean)
    assert a3.abs().max() <= 1.0


def test_resampling_on_episode_start_and_every_n_steps():
    noise = _noise(_actor(), param_sigma_init=0.1, seed=0)
    with set_exploration_type(ExplorationType.RANDOM):
        noise(_obs(is_init=True))
        w0 = _perturbed_flat(noise)
        noise(_obs(is_init=False))
        assert torch.equal(w0, _perturbed_flat(noise)), "no resample mid-episode"
        noise(_obs(is_init=True))
        assert not torch.equal(w0, _perturbed_flat(noise)), "resample at episode start"
    every = _noise(_actor(), param_sigma_init=0.1, param_resample_every=2, seed=0)
    with set_exploration_type(ExplorationType.RANDOM):
        snaps = []
        for _ in range(4):
            every(_obs())
            snaps.append(_perturbed_flat(every))
    assert torch.equal(snaps[0], snaps[1]) and torch.equal(snaps[2], snaps[3])
    assert not torch.equal(snaps[1], snaps[2])


def test_step_adapts_every_k_updates():
    noise = _noise(_actor(), param_sigma_init=0.1, param_adapt_every=2, seed=0)
    m1 = noise.step(_obs())
    assert m1["sigma"] == 0.1 and m1["param_noise_distance"] != m1["param_noise_distance"]  # NaN: not yet measured
    m2 = noise.step(_obs())
    assert m2["sigma"] != 0.1 and m2["param_noise_distance"] > 0


def test_state_dict_round_trip_restores_sigma_and_rng():
    actor = _actor()
    a = _noise(actor, param_sigma_init=0.1, seed=0)
    a.adapt(0.0)
    a.resample()
    state = a.state_dict()
    assert "_sigma" in state and any("extra_state" in k for k in state)
    b = _noise(actor, param_sigma_init=0.3, param_sigma_max=1.0, seed=99)
    b.load_state_dict(state)
    assert b.sigma == a.sigma == pytest.approx(0.101)
    a.resample()
    b.resample()
    assert torch.equal(_perturbed_flat(a), _perturbed_flat(b))


def test_weight_sync_payload_carries_perturbed_weights_and_sigma():
    """Collectors sync TensorDict.from_module(policy): it must include the perturbed copy and sigma."""
    actor = _actor()
    noise = _noise(actor, seed=0)
    policy = TensorDictSequential(actor, noise)
    keys = {".".join(k) for k in TensorDict.from_module(policy).keys(True, True)}
    assert any(k.startswith("module.1.perturbed_actor.") for k in keys)
    assert "module.1._sigma" in keys
    fast = {".".join(k) for k in TensorDict.from_module(ParameterNoisePolicy(actor, noise)).keys(True, True)}
    assert fast == keys  # the agent's policy syncs exactly what the plain sequence would


def test_parameter_noise_policy_acts_like_the_sequence_without_the_clean_pass():
    """Under RANDOM exploration the agent's policy gives the sequence's actions (same perturbations) and never
    runs the clean actor; under DETERMINISTIC it is the clean actor."""
    actor = _actor()
    plain = TensorDictSequential(actor, _noise(actor, param_sigma_init=0.1, seed=0))
    fast = ParameterNoisePolicy(actor, _noise(actor, param_sigma_init=0.1, seed=0))
    calls = []
    handle = actor.register_forward_hook(lambda *a: calls.append(1))
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        for is_init in (True, False, True):
            want = plain(_obs(is_init=is_init))["action"]
            n = len(calls)
            got = fast(_obs(is_init=is_init))["action"]
            assert len(calls) == n  # no clean-actor pass
            assert torch.equal(got, want)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        assert torch.equal(fast(_obs())["action"], actor(_obs())["action"])
    handle.remove()
    assert len(calls) >= 4


def test_invalid_arguments_raise():
    with pytest.raises(ValueError, match="alpha"):
        _noise(_actor(), param_alpha=1.0)
    with pytest.raises(ValueError, match="sigma_min"):
        _noise(_actor(), param_sigma_init=2.0, param_sigma_max=1.0)


def test_every_adaptive_param_field_of_the_config_reaches_the_module():
    """Distinct values for each field, so a field passed to the wrong keyword (or not at all) shows."""
    distinct = {"param_sigma_init": 0.3, "param_target_std": 0.25, "param_alpha": 1.5, "param_sigma_min": 0.01}
    noise = _noise(_actor(), **distinct, param_sigma_max=0.9, param_resample_every=3, param_adapt_every=4, seed=11)
    got = (noise.sigma, noise.target_std, noise.alpha, noise.sigma_min, noise.sigma_max)
    assert got == (0.3, 0.25, 1.5, 0.01, 0.9)
    assert (noise.resample_every, noise.adapt_every, noise._generator.initial_seed()) == (3, 4, 11)
