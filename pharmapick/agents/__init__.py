"""Agents: the paper's networks, the algorithm registry (ddpg, td3, sac, self_ddpg) and the update step."""

from pharmapick.agents.candidates import CandidateSelector, make_candidate_selector, q_value
from pharmapick.agents.config import AgentConfig, NoiseConfig, OptimConfig
from pharmapick.agents.factory import ALGOS, NOISES, Agent, check_algo_noise, make_agent, make_noise
from pharmapick.agents.networks import NetworkConfig
from pharmapick.agents.update import mean_metrics, update

__all__ = [
    "ALGOS",
    "NOISES",
    "Agent",
    "AgentConfig",
    "CandidateSelector",
    "NetworkConfig",
    "NoiseConfig",
    "OptimConfig",
    "check_algo_noise",
    "make_agent",
    "make_candidate_selector",
    "make_noise",
    "mean_metrics",
    "q_value",
    "update",
]
