"""Exploration modules: adaptive parameter-space noise."""

from pharmapick.exploration.param_noise import AdaptiveParameterNoise, unperturbed_parameter_names

__all__ = ["AdaptiveParameterNoise", "unperturbed_parameter_names"]
