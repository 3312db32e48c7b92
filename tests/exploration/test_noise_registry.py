"""The noise registry: every kind found by name, unknown names listing the valid ones, a new kind is one builder."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.modules import AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule

from pharmapick.agents.networks import NetworkConfig, make_actor
from pharmapick.exploration import NOISES, AdaptiveParameterNoise, NoiseConfig, make_noise, register_noise, step_noise
from pharmapick.validation import validate

S = 16
OBS = Composite(observation=Unbounded(shape=(4, S, S)))
ACT = Bounded(-1.0, 1.0, shape=(6,))


def _actor():
    torch.manual_seed(0)
    return make_actor(NetworkConfig(conv_channels=(4, 8)), OBS, ACT)


def _batch(b: int = 8) -> TensorDict:
    return TensorDict(observation=torch.rand(b, 4, S, S, generator=torch.Generator().manual_seed(2)), batch_size=[b])


def test_the_shipped_noises_in_their_order_build_their_modules():
    assert list(NOISES) == ["none", "gaussian", "ou", "adaptive_param"]
    cfg = NoiseConfig(sigma=0.3, param_sigma_init=0.05, seed=0)
    actor = _actor()
    assert make_noise("none", cfg, actor, ACT) is None
    gaussian = make_noise("gaussian", cfg, actor, ACT)
    assert isinstance(gaussian, AdditiveGaussianModule) and float(gaussian.sigma) == pytest.approx(0.3)
    assert isinstance(make_noise("ou", cfg, actor, ACT), OrnsteinUhlenbeckProcessModule)
    param = make_noise("adaptive_param", cfg, actor, ACT)
    assert isinstance(param, AdaptiveParameterNoise) and param.sigma == pytest.approx(0.05)


def test_unknown_noise_is_one_line_listing_the_valid_ones():
    with pytest.raises(ValueError, match=r"^unknown noise 'pink'; valid noises: none, gaussian, ou, adaptive_param$"):
        make_noise("pink", NoiseConfig(), _actor(), ACT)
    with pytest.raises(ValueError, match=r"^unknown noise 'pink'; valid noises: none, gaussian, ou, adaptive_param$"):
        step_noise("pink", None, NoiseConfig(), _batch())
    assert [str(v) for v in validate(NoiseConfig(kind="pink"))] == [
        "kind=pink: must be one of none, gaussian, ou, adaptive_param"
    ]


def test_each_kind_steps_as_registered():
    cfg = NoiseConfig(sigma=0.3, param_sigma_init=0.1, param_target_std=10.0, param_alpha=1.5, seed=0)
    actor = _actor()
    assert step_noise("none", None, cfg, _batch()) == {}
    gaussian = make_noise("gaussian", cfg, actor, ACT)
    assert float(step_noise("gaussian", gaussian, cfg, _batch())["train/sigma"]) == pytest.approx(0.3)
    param = make_noise("adaptive_param", cfg, actor, ACT)
    m = step_noise("adaptive_param", param, cfg, _batch())
    # d is far below delta = 10: sigma grows once by alpha, and the step reports the distance it measured.
    assert float(m["train/sigma"]) == pytest.approx(0.15) and param.sigma == pytest.approx(0.15)
    distance = float(m["train/param_noise_distance"])
    assert distance == float(param.last_distance) and 0 < distance < 10.0


def test_a_new_noise_is_one_registered_builder():
    seen = []

    def step(noise, cfg, batch):
        seen.append(batch.batch_size[0])
        return {"train/sigma": torch.tensor(cfg.sigma)}

    @register_noise("constant_test", step=step)
    def build(cfg, actor, action_spec):
        return AdditiveGaussianModule(spec=action_spec, sigma_init=cfg.sigma, sigma_end=cfg.sigma)

    try:
        cfg = NoiseConfig(kind="constant_test", sigma=0.25)
        assert validate(cfg) == []
        module = make_noise("constant_test", cfg, _actor(), ACT)
        assert float(module.sigma) == pytest.approx(0.25)
        assert float(step_noise("constant_test", module, cfg, _batch(5))["train/sigma"]) == pytest.approx(0.25)
        assert seen == [5]
    finally:
        NOISES.pop("constant_test", None)
    assert [str(v) for v in validate(cfg)] == ["kind=constant_test: must be one of none, gaussian, ou, adaptive_param"]
