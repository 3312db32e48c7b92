"""Named factories the training run is assembled from (TorchRL sota-implementations style): the env with its
perception stack, the agent, the evaluation policy. Collection: :mod:`~pharmapick.training.collection`; replay:
:mod:`~pharmapick.training.replay`."""

from __future__ import annotations

import copy

import torch
from torchrl.data import Composite
from torchrl.envs import EnvBase, TransformedEnv

from pharmapick.agents import Agent, AlgoConfig, InferencePolicy, make_agent
from pharmapick.envs.pick_env import PharmacyPickEnv
from pharmapick.envs.stack import make_perception_env
from pharmapick.seeding import run_streams
from pharmapick.training.config import TrainConfig, run_catalogue, segmentation_mode


def make_base_env(cfg: TrainConfig, seed: int) -> EnvBase:
    """The simulation alone (no perception) as ``cfg.env`` and ``cfg.robot`` describe it."""
    e = cfg.env
    return PharmacyPickEnv(
        scene=e.scene,
        robot=cfg.robot.name,
        seed=seed,
        catalogue=run_catalogue(cfg),
        criteria=e.criteria,
        cell=e.cell(segmentation_mode(cfg)),
        today=cfg.catalogue.today,
    )


def make_pick_env(
    cfg: TrainConfig, seed: int, selection: str | None = None, evaluation: bool = False
) -> TransformedEnv:
    """Simulation + perception transforms for one training worker, or for evaluation (all candidates kept)."""
    base = make_base_env(cfg, seed)
    pcfg = copy.deepcopy(cfg.perception)
    if selection is not None:
        pcfg.selection = selection
    return make_perception_env(seed=seed, perception=pcfg, base_env=base, with_candidates=evaluation)


def agent_config(cfg: TrainConfig) -> AlgoConfig:
    """The algo group (the algorithm's config, with the noise group in it); the noise seeded from the run seed."""
    agent_cfg = copy.deepcopy(cfg.algo)
    if agent_cfg.noise.seed is None:
        agent_cfg.noise.seed = run_streams(cfg.seed).noise
    return agent_cfg


def make_training_agent(cfg: TrainConfig, env: EnvBase, device: torch.device | str = "cpu") -> Agent:
    """The configured algorithm on the env's specs, its networks created on ``device``."""
    obs_key = cfg.algo.network.observation_key
    device = torch.device(device)
    obs_spec = Composite({obs_key: env.observation_spec[obs_key]}).to(device)
    with device:  # every parameter, buffer and TorchRL loss constant is made there
        return make_agent(agent_config(cfg), obs_spec, env.action_spec.to(device))


def make_eval_policy(agent: Agent) -> InferencePolicy:
    """Inference policy: critic-argmax candidate choice, clean actor, optional critic refinement, in the networks
    ``algo.eval_networks`` names, on the agent's device (:class:`~pharmapick.agents.inference.InferencePolicy`)."""
    return InferencePolicy(agent)
