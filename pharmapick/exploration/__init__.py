"""Exploration: adaptive parameter-space noise and the noise registry (none, gaussian, ou, adaptive_param)."""

from pharmapick.exploration.noise import NOISES, NoiseConfig, make_noise, step_noise
from pharmapick.exploration.param_noise import AdaptiveParameterNoise, unperturbed_parameter_names

__all__ = ["NOISES", "AdaptiveParameterNoise", "NoiseConfig", "make_noise", "step_noise", "unperturbed_parameter_names"]
