"""Inference-time choices made with the critic: which candidate to act on, and the action within it.

* :class:`CandidateSelector` (:func:`make_candidate_selector`): score each candidate crop by Q(c, mu(c)) and act
  on the best one;
* :class:`CriticRefinement`: after the actor, refine mu(s) inside the chosen candidate by scoring samples around it.

:class:`~pharmapick.agents.inference.InferencePolicy` puts them together with the actor, in the networks evaluation
acts with.

The env may provide ``candidates`` [*B, K, C, S, S] and ``candidate_mask`` [*B, K] (the detector's candidate
grasp regions). :class:`CandidateSelector` writes the best valid crop to ``observation`` (plus
``candidate_index`` [*B] and ``candidate_value`` [*B]); put it before the policy in a
``TensorDictSequential``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pharmapick.agents.base import Agent
from pharmapick.agents.networks import GraspActor, GraspCritic

__all__ = ["CandidateSelector", "CriticRefinement", "make_candidate_selector"]

Scorer = Callable[[torch.Tensor], torch.Tensor]


def _shared_scorer(actor: GraspActor, critic: GraspCritic) -> Scorer:
    """Encode each crop once and reuse the features for mu and Q (shared-encoder agents)."""

    def score(obs: torch.Tensor) -> torch.Tensor:
        features = actor.encoder(obs)
        return critic.from_features(features, actor.from_features(features)).squeeze(-1)

    return score


def _generic_scorer(agent: Agent, actor: TensorDictModule) -> Scorer:
    key = agent.cfg.network.observation_key

    def score(obs: torch.Tensor) -> torch.Tensor:
        td = TensorDict({key: obs}, batch_size=obs.shape[:-3])
        return agent.q_value(actor(td))

    return score


class CandidateSelector(TensorDictModuleBase):
    """Pick argmax_k Q(c_k, mu(c_k)) over valid candidates and write it as the observation."""

    def __init__(self, score: Scorer, *, observation_key: str = "observation") -> None:
        super().__init__()
        self.score = score
        self.observation_key = observation_key
        self.in_keys = ["candidates", "candidate_mask"]
        self.out_keys = [observation_key, "candidate_index", "candidate_value"]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Score [*B, K] candidates; rows with no valid candidate get index 0 and value -inf."""
        cand = tensordict.get("candidates")
        mask = tensordict.get("candidate_mask").to(torch.bool)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            q = self.score(cand)
        q = q.masked_fill(~mask, float("-inf"))
        value, index = q.max(dim=-1)
        gather_idx = index.reshape(*index.shape, 1, 1, 1, 1).expand(*index.shape, 1, *cand.shape[-3:])
        tensordict.set(self.observation_key, cand.gather(-4, gather_idx).squeeze(-4))
        tensordict.set("candidate_index", index)
        tensordict.set("candidate_value", value)
        return tensordict


def make_candidate_selector(agent: Agent) -> CandidateSelector:
    """A selector using the agent's actor and trained critic (one encoder pass when it is shared)."""
    actor_mod, critic_mod = agent.actor.module, agent.critic.module
    if agent.shared_encoder and isinstance(actor_mod, GraspActor) and isinstance(critic_mod, GraspCritic):
        score = _shared_scorer(actor_mod, critic_mod)
    else:
        score = _generic_scorer(agent, agent.actor)
    return CandidateSelector(score, observation_key=agent.cfg.network.observation_key)


class CriticRefinement(TensorDictModuleBase):
    """After the actor: score mu(s) and ``samples`` actions drawn around it with the critic, act on the best.

    One round of QT-Opt's cross-entropy search, centred on the actor: the critic has seen these neighbourhoods in
    training (exploration perturbs mu), so it can correct small actor errors inside the chosen candidate.
    Deterministic: the samples come from a generator reseeded on every call, so evaluation is reproducible.
    """

    def __init__(self, agent: Agent, samples: int, sigma: float, seed: int = 0) -> None:
        super().__init__()
        if samples < 1 or sigma <= 0:
            raise ValueError(f"refinement needs samples >= 1 and sigma > 0, got {samples}, {sigma}")
        self.agent, self.samples, self.sigma, self.seed = agent, samples, sigma, seed
        key = agent.cfg.network.observation_key
        self.in_keys = [key, "action"]
        self.out_keys = ["action", "action_value"]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Replace ``action`` [*B, A] by the best-scoring of mu(s) and its samples."""
        key = self.agent.cfg.network.observation_key
        mu, obs = tensordict.get("action"), tensordict.get(key)
        batch = mu.shape[:-1]
        g = torch.Generator().manual_seed(self.seed)
        noise = torch.randn(self.samples, *mu.shape, generator=g).to(mu.device) * self.sigma  # CPU draws: same values
        cand = torch.cat([mu.unsqueeze(0), (mu.unsqueeze(0) + noise).clamp(-1.0, 1.0)])  # [N + 1, *B, A]
        n = cand.shape[0]
        td = TensorDict({key: obs.unsqueeze(0).expand(n, *obs.shape), "action": cand}, batch_size=[n, *batch])
        q = self.agent.q_value(td)  # [N + 1, *B]
        value, best = q.max(dim=0)
        index = best.reshape(1, *batch, 1).expand(1, *mu.shape)
        tensordict.set("action", cand.gather(0, index).squeeze(0))
        tensordict.set("action_value", value)
        return tensordict
