"""The update's noise step belongs to Agent.update: once per update, on the batch, before any optimiser step;
an algorithm's learn() never calls it. The algorithm's facts live on its config class, which knows no Agent."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded

import pharmapick.agents.config
from pharmapick.agents import ALGOS, NetworkConfig, algo_config, algorithm, make_agent
from pharmapick.agents.algos.ddpg import DDPG, DDPGConfig
from pharmapick.validation import validate

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

S = 16
OBS = Composite(observation=Unbounded(shape=(4, S, S)))
ACT = Bounded(-1.0, 1.0, shape=(6,))


def _agent(algo: str, noise: str | None = None):
    cfg = algo_config(algo, network=NetworkConfig(conv_channels=(4, 8)))
    cfg.noise.kind = noise
    cfg.noise.seed = 0
    torch.manual_seed(0)
    return make_agent(cfg, OBS, ACT)


def _batch(b: int = 16, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    done = torch.ones(b, 1, dtype=torch.bool)
    return TensorDict(
        {
            "observation": torch.rand(b, 4, S, S, generator=g),
            "action": torch.rand(b, 6, generator=g) * 2 - 1,
            ("next", "observation"): torch.rand(b, 4, S, S, generator=g),
            ("next", "reward"): torch.where(torch.rand(b, 1, generator=g) > 0.5, 1.0, -1.0),
            ("next", "done"): done,
            ("next", "terminated"): done.clone(),
        },
        [b],
    )


def _record_order(agent, monkeypatch) -> list[str]:
    """Log 'noise' for each noise step and the optimiser's name for each optimiser step."""
    log: list[str] = []
    adapt = agent.adapt_noise
    monkeypatch.setattr(agent, "adapt_noise", lambda batch: (log.append("noise"), adapt(batch))[1])
    for name, opt in agent.optimizers.items():
        step = opt.step
        monkeypatch.setattr(opt, "step", lambda *a, _n=name, _s=step, **k: (log.append(_n), _s(*a, **k))[1])
    return log


@pytest.mark.parametrize("algo", ALGOS)
def test_the_update_takes_one_noise_step_before_any_optimiser_step(algo, monkeypatch):
    agent = _agent(algo)
    log = _record_order(agent, monkeypatch)
    for i in range(3):
        agent.update(_batch(seed=i))
    one = {"ddpg": ["critic", "actor"], "self_ddpg": ["critic", "actor"], "sac": ["critic", "actor", "alpha"]}
    one["redq"] = one["sac"]
    if algo == "td3":  # the actor every policy_delay = 2 updates
        expected = ["noise", "critic", "actor", "noise", "critic", "noise", "critic", "actor"]
    else:
        expected = ["noise", *one[algo]] * 3
    assert log == expected


def test_learn_alone_leaves_the_noise_alone(monkeypatch):
    agent = _agent("self_ddpg")
    log = _record_order(agent, monkeypatch)
    batch = _batch()
    metrics = agent.learn(batch, agent.forward_losses(batch))
    assert log == ["critic", "actor"] and "train/sigma" not in metrics
    assert agent.noise.sigma == 0.1 and agent.noise.get_extra_state()["updates"] == 0


def test_self_ddpg_sigma_adapts_once_per_update_by_eq_12():
    agent = _agent("self_ddpg")
    cfg = agent.cfg.noise
    sigma = cfg.param_sigma_init
    moves = []
    for i in range(6):
        m = agent.update(_batch(seed=i))
        d = float(m["train/param_noise_distance"])
        grown = d < cfg.param_target_std
        sigma = min(max(sigma * cfg.param_alpha if grown else sigma / cfg.param_alpha, cfg.param_sigma_min), 1.0)
        moves.append(grown)
        assert agent.noise.sigma == pytest.approx(sigma, rel=1e-12)
        assert float(m["train/sigma"]) == pytest.approx(sigma, rel=1e-6)  # the metric is float32
        assert agent.noise.get_extra_state()["updates"] == agent.num_updates == i + 1
    assert agent.noise.sigma != cfg.param_sigma_init
    assert agent.noise.sigma == pytest.approx(0.1 * 1.01 ** (2 * sum(moves) - len(moves)), rel=1e-12)


def test_sac_noise_is_untouched():
    agent = _agent("sac")
    assert agent.noise_kind == "none" and agent.noise is None and agent.policy is agent.actor
    calls = []
    adapt = agent.adapt_noise
    agent.adapt_noise = lambda batch: calls.append(adapt(batch)) or calls[-1]
    metrics = [agent.update(_batch(seed=i)) for i in range(2)]
    assert calls == [{}, {}]
    assert set(metrics[0]) == {
        "train/loss_actor",
        "train/loss_value",
        "train/loss_alpha",
        "train/alpha",
        "train/entropy",
        "train/actor_updated",
        "train/q_mean",
        "train/target_mean",
        "train/td_error",
    }


def test_the_algorithm_facts_live_on_the_config_classes():
    facts = {
        name: (
            cls.config_class.resolve_noise(None),
            cls.config_class.noises,
            cls.config_class.resolve_eval_networks(None),
        )
        for name in ALGOS
        for cls in [algorithm(name)]
    }
    assert facts == {
        "ddpg": ("gaussian", None, "target"),
        "redq": ("none", ("none",), "online"),
        "sac": ("none", ("none",), "online"),
        "self_ddpg": ("adaptive_param", None, "target"),
        "td3": ("gaussian", None, "online"),
    }
    sac = algo_config("sac")
    sac.noise.kind = "gaussian"
    assert [str(v) for v in validate(sac)] == [
        "noise.kind=gaussian: noise 'gaussian' is not valid with algo 'sac': sac explores through its stochastic "
        "policy; valid noises for sac: none"
    ]
    assert [str(v) for v in validate(algo_config("td3", eval_networks="target"))] == [
        "eval_networks=target: eval_networks=target is not available for td3; valid for td3: online"
    ]
    assert [str(v) for v in validate(DDPGConfig(name="td3"))] == [
        "name=td3: not the algorithm of a DDPGConfig; choose it with algo=td3"
    ]
    assert [str(v) for v in validate(DDPGConfig(name="ppo"))] == [
        "name=ppo: must be one of ddpg, redq, sac, self_ddpg, td3"
    ]


def test_an_agent_that_declares_a_fact_itself_is_refused():
    from pharmapick.agents import register_algorithm

    class Misplaced(DDPG):
        name = "ddpg"
        config_class = DDPGConfig
        default_noise = "ou"

    with pytest.raises(TypeError, match=r"^Misplaced sets default_noise: an algorithm's facts live on its config"):
        register_algorithm(Misplaced)
    assert algorithm("ddpg") is DDPG


def test_the_config_module_knows_no_agent():
    """Data does not know behaviour: agents/config.py imports neither agents/base.py nor the algorithms, anywhere."""
    tree = ast.parse(Path(pharmapick.agents.config.__file__).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            imported.add(node.module or "")
        elif isinstance(node, ast.Import):
            imported.update(alias.name for alias in node.names)
    assert {m for m in imported if m.startswith("pharmapick")} == {
        "pharmapick.agents.networks",
        "pharmapick.exploration.noise",
        "pharmapick.validation",
    }
