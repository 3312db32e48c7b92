"""The trained policy at inference: :class:`InferencePolicy`, the one object evaluation episodes act with, the grasp
planner ranks candidates with and the ONNX export traces.

On a frame's candidate crops it scores each candidate by Q(c, mu(c)) (:class:`CandidateSelector`'s scorer), acts in
the best one with the clean actor and, where ``algo.refine_samples`` asks for it, refines that action with the critic
(:class:`CriticRefinement`), all in the networks evaluation acts with (``algo.eval_networks``: online, or the
Polyak-averaged targets) and on the agent's device. Three views of that one policy:

* ``policy(td)``: the evaluation env's policy (``candidates``, ``candidate_mask``, ``candidate_boxes`` ->
  ``action`` in the chosen candidate, ``candidate_index``, ``candidate_box``, ...);
* :meth:`InferencePolicy.score`: the action in every candidate and its Q, the planner's ranking (its best is the
  evaluation's choice);
* :meth:`InferencePolicy.acting_networks`: a standalone copy of the networks, ``candidates -> (action, q)``, for the
  ONNX export (which checks it against :meth:`~InferencePolicy.score`).

Like robomimic's ``policy_from_checkpoint`` or LeRobot's ``from_pretrained``, :meth:`InferencePolicy.from_state`
builds it from a checkpoint's config and agent state.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pharmapick.agents.algos import algorithm, make_agent
from pharmapick.agents.base import Agent
from pharmapick.agents.candidate_choice import CriticRefinement, make_candidate_selector
from pharmapick.agents.networks import GraspActor, GraspCritic
from pharmapick.perception.selection import apply_selection
from pharmapick.validation import typed_config

__all__ = ["ActingNetworks", "InferencePolicy", "StochasticActingNetworks"]


class InferencePolicy(TensorDictModuleBase):
    """``agent``'s evaluation policy (see the module docstring); it follows the agent's weights as they change."""

    def __init__(self, agent: Agent) -> None:
        super().__init__()
        self.__dict__["agent"] = agent  # referenced, not registered: its weights belong to the loss
        self.device = agent.device
        self.selector = make_candidate_selector(agent)
        cfg = agent.cfg
        self.refine = CriticRefinement(agent, cfg.refine_samples, cfg.refine_sigma) if cfg.refine_samples > 0 else None
        parts = [self.selector, _ChosenCandidateBox(), agent.actor, *([self.refine] if self.refine else [])]
        self.sequence = TensorDictSequential(*parts)
        self.in_keys, self.out_keys = list(self.sequence.in_keys), list(self.sequence.out_keys)

    @classmethod
    def from_state(
        cls,
        algo: Mapping[str, Any],
        state: Mapping[str, Any],
        observation_shape: tuple[int, int, int],
        device: torch.device | str = "cpu",
    ) -> InferencePolicy:
        """The policy of a trained agent: its ``algo`` config node (as a checkpoint stores it) and its
        ``agent.state_dict()`` (optimisers optional), on candidate crops of ``observation_shape`` (C, S, S)."""
        acfg = typed_config(algorithm(algo["name"]).config_class, algo)
        device = torch.device(device)
        obs_spec = Composite({acfg.network.observation_key: Unbounded(observation_shape, dtype=torch.float32)})
        with device:  # every parameter, buffer and loss constant made there (as trainer.device does)
            agent = make_agent(acfg, obs_spec.to(device), Bounded(-1.0, 1.0, (6,), dtype=torch.float32, device=device))
        agent.load_state_dict(state)  # copies the (CPU) checkpoint tensors into the device's networks
        return cls(agent)

    @property
    def eval_networks(self) -> str:
        """The networks it acts with: ``online`` or ``target``."""
        return self.agent.eval_networks

    def acting(self) -> contextlib.AbstractContextManager:
        """Context in which the agent's actor and critic hold the weights evaluation acts with."""
        return self.agent.target_networks() if self.eval_networks == "target" else contextlib.nullcontext()

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Act in the best of ``tensordict``'s candidates; a CPU env's inputs go to the agent's device and the
        outputs come back."""
        if self.device.type == "cpu":
            with self.acting():
                return self.sequence(tensordict)
        keys = [k for k in self.in_keys if k in tensordict.keys(include_nested=True)]
        with self.acting():
            out = self.sequence(tensordict.select(*keys).to(self.device))
        return tensordict.update(out.select(*self.out_keys).to(tensordict.device))

    @torch.no_grad()
    def score(self, crops: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(actions [K, 6], Q [K]) on the CPU of candidate crops [K, C, S, S]: the action the policy takes in each
        candidate (refined one candidate at a time, as ``forward`` refines its choice) and its ranking score."""
        key = self.agent.cfg.network.observation_key
        obs = crops.to(self.device)
        with self.acting(), set_exploration_type(ExplorationType.DETERMINISTIC):
            q = self.selector.score(obs)
            actions = self.agent.actor(TensorDict({key: obs}, batch_size=obs.shape[:1]))["action"]
            if self.refine is not None and len(obs):
                actions = torch.stack(
                    [
                        self.refine(TensorDict({key: o, "action": a}, batch_size=[]))["action"]
                        for o, a in zip(obs, actions, strict=True)
                    ]
                )
        return actions.float().cpu(), q.float().cpu()

    def acting_networks(self) -> nn.Module:
        """A standalone copy (eval mode) of the networks it acts with, ``candidates -> (action, q)``; a policy that
        refines actions with the critic, or whose networks are not the shipped actor/critic designs: one-line error."""
        agent = self.agent
        if self.refine is not None:
            raise ValueError(
                f"algo.refine_samples={agent.cfg.refine_samples}: the critic's action refinement is not exported; "
                "export a policy with refine_samples=0 or plan on torch (GraspPlanner.from_checkpoint)"
            )
        loss = agent.loss
        with self.acting():  # copy the weights evaluation acts with while they are in the modules
            actor, critic = copy.deepcopy(agent.actor.module), copy.deepcopy(agent.critic.module)
            if hasattr(loss, "qvalue_network_params"):  # a TorchRL critic ensemble: its first critic's trained weights
                with loss.qvalue_network_params[0].to_module(loss.qvalue_network):
                    trained = {k: v.detach().clone() for k, v in loss.qvalue_network.module.state_dict().items()}
                critic.load_state_dict(trained)
        if not isinstance(critic, GraspCritic):
            raise ValueError(f"{agent.name}: its critic is not a GraspCritic; the ONNX export does not know it")
        if isinstance(actor, GraspActor):
            return ActingNetworks(actor, critic).eval()
        # a ProbabilisticActor's module: [TensorDictModule(nn.Sequential(GraspActor, NormalParamExtractor)), sampler]
        first = actor[0] if isinstance(actor, nn.ModuleList | nn.Sequential) and len(actor) else None
        net = getattr(first, "module", None)
        if isinstance(net, nn.Sequential) and isinstance(net[0], GraspActor):
            return StochasticActingNetworks(net, critic).eval()
        raise ValueError(f"{agent.name}: its actor is not a GraspActor design; the ONNX export does not know it")


class _ChosenCandidateBox(TensorDictModuleBase):
    """After critic-argmax selection, make the chosen crop the acted-on candidate (``candidate_box`` is what the
    action mapping reads), via perception's own :func:`~pharmapick.perception.selection.apply_selection`."""

    in_keys = ["candidates", "candidate_boxes", "candidate_index"]
    out_keys = ["observation", "candidate_box", "candidate_index"]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        return apply_selection(td, td.get("candidate_index"))


class ActingNetworks(nn.Module):
    """``candidates -> (action, q)`` of a deterministic actor and its critic (ddpg, td3, self_ddpg and variants)."""

    def __init__(self, actor: GraspActor, critic: GraspCritic) -> None:
        super().__init__()
        self.actor, self.critic = actor, critic

    def forward(self, candidates: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The clean action [K, 6] in each candidate and its Q [K]."""
        action = self.actor(candidates)
        return action, self.critic(candidates, action).squeeze(-1)


class StochasticActingNetworks(nn.Module):
    """The same for a TanhNormal actor (sac, redq): its deterministic action is tanh of the location."""

    def __init__(self, net: nn.Module, critic: GraspCritic) -> None:
        super().__init__()
        self.net, self.critic = net, critic

    def forward(self, candidates: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The deterministic action [K, 6] in each candidate and its Q [K]."""
        loc, _scale = self.net(candidates)
        action = torch.tanh(loc)
        return action, self.critic(candidates, action).squeeze(-1)
