"""Exploration: adaptive parameter-space noise and the noise registry (none, gaussian, ou, adaptive_param)."""

from pharmapick.exploration.noise import (
    NOISES,
    NoiseConfig,
    NoiseKind,
    make_noise,
    noise_kind,
    register_noise,
    step_noise,
)
from pharmapick.exploration.param_noise import AdaptiveParameterNoise, unperturbed_parameter_names

__all__ = [
    "NOISES",
    "AdaptiveParameterNoise",
    "NoiseConfig",
    "NoiseKind",
    "make_noise",
    "noise_kind",
    "register_noise",
    "step_noise",
    "unperturbed_parameter_names",
]
