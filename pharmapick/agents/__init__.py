"""Agents: the paper's networks, one module per algorithm (:mod:`pharmapick.agents.algos`: ddpg, self_ddpg, td3,
sac) behind one interface (:class:`~pharmapick.agents.base.Agent`), inference-time candidate choice
(:mod:`pharmapick.agents.candidate_choice`) and the trained policy as evaluation, the planner and the export run it
(:class:`~pharmapick.agents.inference.InferencePolicy`)."""

from pharmapick.agents.algos import ALGORITHMS, algo_config, algorithm, make_agent
from pharmapick.agents.base import Agent, mean_metrics, register_algorithm
from pharmapick.agents.candidate_choice import CandidateSelector, make_candidate_selector
from pharmapick.agents.config import AlgoConfig, OptimConfig
from pharmapick.agents.inference import InferencePolicy
from pharmapick.agents.networks import NetworkConfig
from pharmapick.exploration.noise import NOISES, NoiseConfig

ALGOS: tuple[str, ...] = tuple(sorted(ALGORITHMS))
"""Registered algorithm names."""

__all__ = [
    "ALGORITHMS",
    "ALGOS",
    "NOISES",
    "Agent",
    "AlgoConfig",
    "CandidateSelector",
    "InferencePolicy",
    "NetworkConfig",
    "NoiseConfig",
    "OptimConfig",
    "algo_config",
    "algorithm",
    "make_agent",
    "make_candidate_selector",
    "mean_metrics",
    "register_algorithm",
]
