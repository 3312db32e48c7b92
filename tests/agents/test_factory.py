"""Agent registry: errors, one real update per algorithm, delayed td3 updates, optimisers, checkpoints."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded

from pharmapick.agents import ALGOS, AlgoConfig, NetworkConfig, algo_config, make_agent, mean_metrics
from pharmapick.validation import validate

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

S = 16
OBS = Composite(observation=Unbounded(shape=(4, S, S)))
ACT = Bounded(-1.0, 1.0, shape=(6,))


def _cfg(algo: str, noise: str | None = None) -> AlgoConfig:
    cfg = algo_config(algo, network=NetworkConfig(conv_channels=(4, 8)))
    cfg.noise.kind = noise
    cfg.noise.seed = 0
    return cfg


def _batch_from_specs(b: int = 16, seed: int = 0) -> TensorDict:
    """A replay batch shaped by the env contract: one-step episodes, reward in {+1, -1}."""
    torch.manual_seed(seed)
    obs, nxt = OBS.rand((b,)), OBS.rand((b,))
    done = torch.ones(b, 1, dtype=torch.bool)
    reward = torch.where(torch.rand(b, 1) > 0.5, 1.0, -1.0)
    td = TensorDict({**obs, "action": ACT.rand((b,))}, [b])
    td["next"] = TensorDict({**nxt, "reward": reward, "done": done, "terminated": done.clone()}, [b])
    return td


def _learner_step(agent, batch: TensorDict) -> dict:
    """What train.py does per update: the noise step (Eq. 11-12) and the gradient step."""
    return agent.update(batch)


def _params(agent):
    return {k: v.detach().clone() for k, v in agent.loss.state_dict().items() if torch.is_tensor(v)}


def test_unknown_algo_lists_valid_names():
    with pytest.raises(ValueError, match=r"unknown algo 'ppo'; valid algos: ddpg, redq, sac, self_ddpg, td3$"):
        make_agent("ppo", OBS, ACT)


def test_a_config_of_another_algorithm_is_refused():
    from pharmapick.agents import algorithm

    with pytest.raises(TypeError, match="td3 needs a TD3Config, got DDPGConfig"):
        algorithm("td3")(_cfg("ddpg"), OBS, ACT)


@pytest.mark.parametrize(("algo", "noise"), [("sac", "adaptive_param"), ("sac", "ou"), ("sac", "gaussian")])
def test_impossible_pairs_raise(algo, noise):
    with pytest.raises(ValueError, match=f"noise '{noise}' is not valid with algo '{algo}'"):
        make_agent(_cfg(algo, noise), OBS, ACT)


def test_unknown_noise_raises():
    with pytest.raises(ValueError, match="valid noises"):
        make_agent(_cfg("ddpg", "pink"), OBS, ACT)


@pytest.mark.parametrize("algo", ALGOS)
def test_one_real_update_per_algorithm(algo):
    agent = make_agent(_cfg(algo), OBS, ACT)
    before = _params(agent)
    metrics = _learner_step(agent, _batch_from_specs())
    expected = {"train/loss_actor", "train/loss_value", "train/q_mean", "train/target_mean", "train/td_error"}
    assert expected <= set(metrics) and all(isinstance(v, torch.Tensor) and v.ndim == 0 for v in metrics.values())
    assert math.isfinite(metrics["train/loss_value"]) and math.isfinite(metrics["train/q_mean"])
    after = _params(agent)
    assert any(not torch.equal(before[k], after[k]) for k in before), "no parameter moved"
    if algo == "self_ddpg":
        assert {"train/sigma", "train/param_noise_distance"} <= set(metrics)
    if algo == "sac":
        assert {"train/alpha", "train/entropy", "train/loss_alpha"} <= set(metrics)


@pytest.mark.parametrize("noise", ["none", "gaussian", "ou", "adaptive_param"])
def test_ddpg_takes_every_noise(noise):
    agent = make_agent(_cfg("ddpg", noise), OBS, ACT)
    assert (agent.noise is None) == (noise == "none")
    metrics = _learner_step(agent, _batch_from_specs())
    assert ("train/sigma" in metrics) == (noise != "none")


def test_td3_delays_policy_updates():
    agent = make_agent(_cfg("td3"), OBS, ACT)
    flags = []
    for i in range(4):
        actor_before = [p.detach().clone() for p in agent.loss.actor_network_params.values(True, True)]
        flags.append(agent.update(_batch_from_specs(seed=i))["train/actor_updated"])
        moved = any(
            not torch.equal(a, b)
            for a, b in zip(actor_before, agent.loss.actor_network_params.values(True, True), strict=True)
        )
        assert moved == bool(flags[-1])
    assert flags == [1.0, 0.0, 1.0, 0.0]


@pytest.mark.parametrize("algo", ALGOS)
def test_optimisers_partition_parameters_with_paper_adam_defaults(algo):
    agent = make_agent(_cfg(algo), OBS, ACT)
    seen: set[int] = set()
    for name, opt in agent.optimizers.items():
        group = opt.param_groups[0]
        assert (group["betas"], group["eps"]) == ((0.9, 0.999), 1e-8)
        if name != "alpha":
            assert group["lr"] == 1e-3
        ids = {id(p) for g in opt.param_groups for p in g["params"]}
        assert not ids & seen, "a parameter is stepped by two optimisers"
        seen |= ids
    trainable = {id(p) for p in agent.loss.parameters() if p.requires_grad}
    assert trainable == seen
    if agent.shared_encoder:
        enc = {id(p) for p in agent.actor.module.encoder.parameters()}
        critic_ids = {id(p) for g in agent.optimizers["critic"].param_groups for p in g["params"]}
        assert enc <= critic_ids


@pytest.mark.parametrize("algo", ALGOS)
def test_state_dict_round_trip(algo):
    a = make_agent(_cfg(algo), OBS, ACT)
    for i in range(3):
        a.update(_batch_from_specs(seed=i))
    if a.noise is not None and hasattr(a.noise, "adapt"):
        a.noise.adapt(0.0)
    state = a.state_dict()
    torch.manual_seed(123)  # a fresh agent with different weights
    b = make_agent(_cfg(algo), OBS, ACT)
    b.load_state_dict(state)
    pa, pb = _params(a), _params(b)
    assert pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)
    assert b.num_updates == a.num_updates == 3
    for key in a.optimizers:
        sa, sb = a.optimizers[key].state_dict()["state"], b.optimizers[key].state_dict()["state"]
        assert sa.keys() == sb.keys() and all(torch.equal(sa[k]["exp_avg"], sb[k]["exp_avg"]) for k in sa)
    if a.noise is not None:
        assert float(b.noise.sigma) == float(a.noise.sigma)
    # Resuming gives the identical next update.
    batch = _batch_from_specs(seed=9)
    torch.manual_seed(5)
    ma = a.update(batch.clone())
    torch.manual_seed(5)
    mb = b.update(batch.clone())
    assert mean_metrics([ma]) == pytest.approx(mean_metrics([mb]), nan_ok=True)


def test_loading_another_algorithms_checkpoint_raises():
    state = make_agent(_cfg("ddpg"), OBS, ACT).state_dict()
    with pytest.raises(ValueError, match="checkpoint is for algo 'ddpg'"):
        make_agent(_cfg("self_ddpg"), OBS, ACT).load_state_dict(state)


def test_an_algorithm_is_one_registered_class():
    """Adding an algorithm: a config dataclass + an Agent subclass under register_algorithm (no other file)."""
    from dataclasses import dataclass

    from hydra.core.config_store import ConfigStore

    from pharmapick.agents import ALGORITHMS, register_algorithm
    from pharmapick.agents.algos.ddpg import DDPG, DDPGConfig
    from pharmapick.agents.config import ALGO_CONFIGS
    from pharmapick.training.config import register_configs

    @dataclass
    class SlowDDPGConfig(DDPGConfig):
        default_noise = "ou"  # a fact of the algorithm, on its config class

        name: str = "slow_ddpg"
        lr_scale: float = 0.5

    class SlowDDPG(DDPG):
        name = "slow_ddpg"
        config_class = SlowDDPGConfig

        def build(self, observation_spec, action_spec):
            super().build(observation_spec, action_spec)
            for opt in self.optimizers.values():
                for group in opt.param_groups:
                    group["lr"] *= self.cfg.lr_scale

    try:
        register_algorithm(SlowDDPG)
        cfg = SlowDDPGConfig(network=NetworkConfig(conv_channels=(4, 8)))
        agent = make_agent(cfg, OBS, ACT)
        assert type(agent) is SlowDDPG and agent.extra["noise"] == "ou"
        assert agent.optimizers["actor"].param_groups[0]["lr"] == pytest.approx(5e-4)
        assert set(_learner_step(agent, _batch_from_specs())) >= {"train/loss_value", "train/sigma"}
        register_configs()
        assert "slow_ddpg.yaml" in ConfigStore.instance().list("schema/algo")
        assert ALGO_CONFIGS["slow_ddpg"] is SlowDDPGConfig and validate(cfg) == []
    finally:
        ALGORITHMS.pop("slow_ddpg", None)
        ALGO_CONFIGS.pop("slow_ddpg", None)


def test_a_config_whose_name_disagrees_is_not_registered():
    from dataclasses import dataclass

    from pharmapick.agents import register_algorithm
    from pharmapick.agents.algos.ddpg import DDPG, DDPGConfig

    @dataclass
    class OtherConfig(DDPGConfig):
        name: str = "other"

    class Mislabelled(DDPG):
        name = "mislabelled"
        config_class = OtherConfig

    with pytest.raises(TypeError, match="config_class\\(\\).name must be 'mislabelled'"):
        register_algorithm(Mislabelled)
