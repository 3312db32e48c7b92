"""Named factories the training run is assembled from (TorchRL sota-implementations style): the env with its
perception stack, the agent, the evaluation policy. Collection: :mod:`~pharmapick.training.collection`; replay:
:mod:`~pharmapick.training.replay`."""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.data import Composite
from torchrl.envs import EnvBase, TransformedEnv

from pharmapick.agents import Agent, AlgoConfig, make_agent, make_candidate_selector
from pharmapick.agents.candidate_choice import CriticRefinement, TargetNetworkPolicy
from pharmapick.envs.pick_env import PharmacyPickEnv
from pharmapick.envs.stack import make_perception_env
from pharmapick.perception.selection import apply_selection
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


class OnDevice(TensorDictModuleBase):
    """Run ``policy`` on ``device`` for a CPU env: its inputs go there, its outputs come back to the CPU."""

    def __init__(self, policy: TensorDictModuleBase, device: torch.device) -> None:
        super().__init__()
        self.policy, self.device = policy, device
        self.in_keys, self.out_keys = list(policy.in_keys), list(policy.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The policy's outputs written into ``tensordict`` (on its own device)."""
        keys = [k for k in self.in_keys if k in tensordict.keys(include_nested=True)]
        out = self.policy(tensordict.select(*keys).to(self.device))
        return tensordict.update(out.select(*self.out_keys).to(tensordict.device))


def make_eval_policy(agent: Agent) -> TensorDictModuleBase:
    """Inference policy: score every candidate by Q(c, mu(c)), act in the best one, clean actor (no noise), then
    optionally refine the action with the critic (``algo.refine_samples``); with the target (Polyak-averaged)
    networks where ``algo.eval_networks`` resolves to ``target``."""
    parts = [make_candidate_selector(agent), _ChosenCandidateBox(), agent.actor]
    if agent.cfg.refine_samples > 0:
        parts.append(CriticRefinement(agent, agent.cfg.refine_samples, agent.cfg.refine_sigma))
    policy = TensorDictSequential(*parts)
    policy = TargetNetworkPolicy(policy, agent) if agent.eval_networks == "target" else policy
    return policy if agent.device.type == "cpu" else OnDevice(policy, agent.device)


class _ChosenCandidateBox(TensorDictModuleBase):
    """After critic-argmax selection, make the chosen crop the acted-on candidate (``candidate_box`` is what the
    action mapping reads), via perception's own :func:`~pharmapick.perception.selection.apply_selection`."""

    in_keys = ["candidates", "candidate_boxes", "candidate_index"]
    out_keys = ["observation", "candidate_box", "candidate_index"]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        return apply_selection(td, td.get("candidate_index"))
