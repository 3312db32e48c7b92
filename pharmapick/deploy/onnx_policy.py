"""The policy on onnxruntime: the ONNX graph of the networks evaluation acts with, and a planner that runs it.

:func:`acting_scorer` builds the plain module ``candidates [K, C, S, S] -> (action [K, 6], q [K])``: the clean
actor's action in each candidate and the critic's Q(c, mu(c)), in the networks evaluation acts with (the
Polyak-averaged copies where ``algo.eval_networks`` resolves to ``target``): what
:meth:`~pharmapick.deploy.GraspPlanner.score` computes on torch. Exported by :mod:`pharmapick.export`, it is run by
:class:`~pharmapick.deploy.planner.OnnxGraspPlanner` (``GraspPlanner.from_export(DIR)``), whose perception,
ranking and action mapping are the torch planner's own (only ``score`` differs).
"""

from __future__ import annotations

import contextlib
import copy

import numpy as np
import torch
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pharmapick.agents import Agent
from pharmapick.agents.networks import GraspActor, GraspCritic

__all__ = ["DETECTOR_WEIGHTS", "MANIFEST", "POLICY_ONNX", "acting_scorer", "check_scorer"]

MANIFEST = "manifest.json"
POLICY_ONNX = "policy.onnx"
DETECTOR_WEIGHTS = "detector.pt"


class ActingScorer(nn.Module):
    """``candidates -> (action, q)`` of a deterministic actor and its critic (ddpg, td3, self_ddpg and variants)."""

    def __init__(self, actor: GraspActor, critic: GraspCritic) -> None:
        super().__init__()
        self.actor, self.critic = actor, critic

    def forward(self, candidates: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        action = self.actor(candidates)
        return action, self.critic(candidates, action).squeeze(-1)


class StochasticActingScorer(nn.Module):
    """The same for a TanhNormal actor (sac, redq): its deterministic action is tanh of the location."""

    def __init__(self, net: nn.Module, critic: GraspCritic) -> None:
        super().__init__()
        self.net, self.critic = net, critic

    def forward(self, candidates: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, _scale = self.net(candidates)
        action = torch.tanh(loc)
        return action, self.critic(candidates, action).squeeze(-1)


def acting_scorer(agent: Agent) -> nn.Module:
    """A standalone copy (eval mode) of the networks ``agent``'s evaluation acts with, as one module; an agent whose
    networks are not the shipped actor/critic designs, or that refines actions with the critic: one-line error."""
    if agent.cfg.refine_samples > 0:
        raise ValueError(
            f"algo.refine_samples={agent.cfg.refine_samples}: the critic's action refinement is not exported; "
            "export a policy with refine_samples=0 or plan on torch (GraspPlanner.from_checkpoint)"
        )
    ctx = agent.target_networks() if agent.eval_networks == "target" else contextlib.nullcontext()
    loss = agent.loss
    with ctx:  # copy the weights evaluation acts with while they are in the modules
        actor, critic = copy.deepcopy(agent.actor.module), copy.deepcopy(agent.critic.module)
        if hasattr(loss, "qvalue_network_params"):  # a TorchRL critic ensemble: its first critic's trained weights
            with loss.qvalue_network_params[0].to_module(loss.qvalue_network):
                trained = {k: v.detach().clone() for k, v in loss.qvalue_network.module.state_dict().items()}
            critic.load_state_dict(trained)
    if not isinstance(critic, GraspCritic):
        raise ValueError(f"{agent.name}: its critic is not a GraspCritic; the ONNX export does not know it")
    if isinstance(actor, GraspActor):
        return ActingScorer(actor, critic).eval()
    # a ProbabilisticActor's module: [TensorDictModule(nn.Sequential(GraspActor, NormalParamExtractor)), sampler]
    first = actor[0] if isinstance(actor, nn.ModuleList | nn.Sequential) and len(actor) else None
    net = getattr(first, "module", None)
    if isinstance(net, nn.Sequential) and isinstance(net[0], GraspActor):
        return StochasticActingScorer(net, critic).eval()
    raise ValueError(f"{agent.name}: its actor is not a GraspActor design; the ONNX export does not know it")


def check_scorer(agent: Agent, scorer: nn.Module, score_torch, crops: torch.Tensor, tol: float = 1e-4) -> float:
    """Largest difference between ``scorer`` and the torch planner's scoring of ``crops``; above ``tol``: error."""
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        a, q = scorer(crops)
    ref_a, ref_q = score_torch(crops.numpy())
    diff = max(float(np.abs(a.numpy() - ref_a).max()), float(np.abs(q.numpy() - ref_q).max()))
    if not diff <= tol:
        raise ValueError(f"{agent.name}: the standalone networks differ from the agent's by {diff:.2e} (> {tol})")
    return diff
