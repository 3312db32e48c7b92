"""The exploration-noise registry (none, gaussian, ou, adaptive_param): ``NoiseConfig`` (Hydra group ``noise``,
package ``algo.noise``), :data:`NOISES` (each kind's builder and per-update step, entered with
:func:`register_noise`), ``make_noise`` and ``step_noise`` (Eq. 11-12 for adaptive parameter noise, sigma for the
others). Adding a noise is one decorated builder here (or in any module imported before the config is checked)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule

from pharmapick.exploration.param_noise import AdaptiveParameterNoise
from pharmapick.validation import Violation, setting

__all__ = ["NOISES", "NoiseConfig", "NoiseKind", "make_noise", "noise_kind", "register_noise", "step_noise"]


@dataclass
class NoiseConfig:
    """Exploration noise; ``kind`` selects a registered one (:data:`NOISES`)."""

    kind: str | None = setting(None, choices=lambda: tuple(NOISES))
    """Noise kind; None picks the algorithm's default (ddpg/td3: gaussian, self_ddpg: adaptive_param, sac:
    none)."""
    sigma: float = setting(0.2, ge=0)
    """gaussian: initial action-noise std; ou: OU sigma."""
    sigma_end: float = setting(0.2, ge=0)
    """gaussian: final std after annealing (equal to sigma = constant)."""
    annealing_steps: int = setting(10_000, ge=1)
    """gaussian/ou: steps over which the noise scale anneals."""
    ou_theta: float = setting(0.15, ge=0)
    """ou: mean-reversion rate. With one-step episodes OU restarts every step (is_init), acting like white
    noise."""
    param_sigma_init: float = setting(0.1, gt=0)
    """adaptive_param: initial parameter std (Plappert et al.: 0.1)."""
    param_target_std: float = setting(0.2, gt=0)
    """adaptive_param: delta, the desired action-space distance (paper/issue: 0.2)."""
    param_alpha: float = setting(1.01, gt=1)
    """adaptive_param: adaptation factor (paper/issue: 1.01)."""
    param_sigma_min: float = setting(1e-3, gt=0)
    """adaptive_param: lower clip of sigma."""
    param_sigma_max: float = setting(1.0, gt=0)
    """adaptive_param: upper clip of sigma."""
    param_resample_every: int | None = setting(None, ge=1)
    """adaptive_param: also resample every N policy calls (None: only at episode starts via is_init)."""
    param_adapt_every: int = setting(1, ge=1)
    """adaptive_param: adapt sigma every K gradient updates."""
    seed: int | None = setting(None, ge=0)
    """adaptive_param: perturbation generator seed (None: drawn from torch's global RNG)."""

    def constraints(self) -> Iterator[Violation]:
        """adaptive_param's sigma starts inside its clip range: sigma_min <= sigma_init <= sigma_max."""
        lo, init, hi = self.param_sigma_min, self.param_sigma_init, self.param_sigma_max
        if lo > hi:
            yield Violation("param_sigma_max", hi, f"must be >= param_sigma_min ({lo:g})")
        elif not lo <= init <= hi:
            between = f"must be in [param_sigma_min, param_sigma_max] = [{lo:g}, {hi:g}]"
            yield Violation("param_sigma_init", init, between)


NoiseBuilder = Callable[[NoiseConfig, TensorDictModule, Bounded], nn.Module | None]
"""(config, clean actor, action spec) -> the module placed after the actor in the exploration policy (None: none)."""
NoiseStep = Callable[[nn.Module, NoiseConfig, TensorDictBase], dict[str, torch.Tensor]]
"""(noise module, config, replay batch) -> its metrics, after the noise's one step of a gradient update."""


@dataclass(frozen=True)
class NoiseKind:
    """A registered exploration noise: how its module is built and what it does once per gradient update."""

    build: NoiseBuilder
    step: NoiseStep | None = None
    """None: nothing to adapt and no metric."""


NOISES: dict[str, NoiseKind] = {}
"""Registered noises by name, in registration order (filled by :func:`register_noise`)."""


def register_noise(name: str, step: NoiseStep | None = None) -> Callable[[NoiseBuilder], NoiseBuilder]:
    """Function decorator: enter a builder under ``name`` in :data:`NOISES`, with its per-update ``step``."""

    def enter(build: NoiseBuilder) -> NoiseBuilder:
        NOISES[name] = NoiseKind(build=build, step=step)
        return build

    return enter


def noise_kind(name: str) -> NoiseKind:
    """The registered noise ``name`` (a one-line ValueError naming the valid ones)."""
    if name not in NOISES:
        raise ValueError(f"unknown noise '{name}'; valid noises: {', '.join(NOISES)}")
    return NOISES[name]


def make_noise(kind: str, cfg: NoiseConfig, actor: TensorDictModule, action_spec: Bounded) -> nn.Module | None:
    """The registered noise ``kind``'s module, placed after the actor in the exploration policy (None: none)."""
    return noise_kind(kind).build(cfg, actor, action_spec)


def step_noise(kind: str, noise: nn.Module | None, cfg: NoiseConfig, batch: TensorDictBase) -> dict[str, torch.Tensor]:
    """One noise step per gradient update: adaptive_param adapts sigma on ``batch`` (Eq. 11-12); every kind but
    none reports its current scale as ``train/sigma`` (adaptive_param also ``train/param_noise_distance``)."""
    step = noise_kind(kind).step
    return {} if step is None or noise is None else step(noise, cfg, batch)


@register_noise("none")
def _no_noise(cfg: NoiseConfig, actor: TensorDictModule, action_spec: Bounded) -> None:
    return None


def _gaussian_step(noise: AdditiveGaussianModule, cfg: NoiseConfig, batch: TensorDictBase) -> dict[str, torch.Tensor]:
    return {"train/sigma": noise.sigma.detach().clone()}


@register_noise("gaussian", step=_gaussian_step)
def _gaussian(cfg: NoiseConfig, actor: TensorDictModule, action_spec: Bounded) -> AdditiveGaussianModule:
    return AdditiveGaussianModule(
        spec=action_spec, sigma_init=cfg.sigma, sigma_end=cfg.sigma_end, annealing_num_steps=cfg.annealing_steps
    )


def _ou_step(noise: OrnsteinUhlenbeckProcessModule, cfg: NoiseConfig, batch: TensorDictBase) -> dict[str, torch.Tensor]:
    return {"train/sigma": noise.eps.detach() * cfg.sigma}


@register_noise("ou", step=_ou_step)
def _ou(cfg: NoiseConfig, actor: TensorDictModule, action_spec: Bounded) -> OrnsteinUhlenbeckProcessModule:
    return OrnsteinUhlenbeckProcessModule(
        spec=action_spec, theta=cfg.ou_theta, sigma=cfg.sigma, annealing_num_steps=cfg.annealing_steps
    )


def _adaptive_param_step(
    noise: AdaptiveParameterNoise, cfg: NoiseConfig, batch: TensorDictBase
) -> dict[str, torch.Tensor]:
    m = noise.step(batch)
    return {
        "train/sigma": torch.tensor(m["sigma"]),
        "train/param_noise_distance": torch.tensor(m["param_noise_distance"]),
    }


@register_noise("adaptive_param", step=_adaptive_param_step)
def _adaptive_param(cfg: NoiseConfig, actor: TensorDictModule, action_spec: Bounded) -> AdaptiveParameterNoise:
    return AdaptiveParameterNoise(
        actor,
        sigma_init=cfg.param_sigma_init,
        target_std=cfg.param_target_std,
        alpha=cfg.param_alpha,
        sigma_min=cfg.param_sigma_min,
        sigma_max=cfg.param_sigma_max,
        resample_every=cfg.param_resample_every,
        adapt_every=cfg.param_adapt_every,
        seed=cfg.seed,
    )
