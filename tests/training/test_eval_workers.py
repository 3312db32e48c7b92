"""Evaluation in worker processes gives what evaluation in the training process gives, episode for episode."""

import pytest
import torch

from pharmapick.training.config import compose_config
from pharmapick.training.eval_workers import EvalWorkers
from pharmapick.training.evaluation import evaluate
from pharmapick.training.factories import make_eval_policy, make_pick_env, make_training_agent

OVERRIDES = ["perception.crop_size=32", "algo=td3"]  # td3: its critics' weights live in the loss, not the modules
SEED = 1_000_000


def _episodes(agent, env, n, workers=None):
    seen = []

    def keep(i, td):
        seen.append((i, td["action"], td["next", "outcome"]))

    return evaluate(make_eval_policy(agent), env, n, SEED, keep, workers), seen


def test_worker_evaluation_equals_in_process_evaluation_and_follows_the_weights():
    torch.manual_seed(0)
    cfg = compose_config(OVERRIDES)
    env = make_pick_env(cfg, seed=SEED, selection="first", evaluation=True)
    try:
        agent = make_training_agent(cfg, env)
        with EvalWorkers(cfg, agent, workers=2, env_seed=SEED) as workers:
            for round_ in range(2):
                if round_:  # new weights: the workers must act with them, not with the first round's
                    with torch.no_grad():
                        for p in agent.loss.parameters():
                            p.add_(0.05 * torch.randn_like(p))
                local, local_eps = _episodes(agent, env, 5)
                remote, remote_eps = _episodes(agent, env, 5, workers)
                assert [i for i, *_ in remote_eps] == list(range(5))
                for (_, a, o), (_, b, p) in zip(local_eps, remote_eps, strict=True):
                    torch.testing.assert_close(a, b, rtol=0, atol=0)
                    assert (o == p).all()
                assert (remote.successes, remote.reasons, remote.per_drug, remote.cornell) == (
                    local.successes,
                    local.reasons,
                    local.per_drug,
                    local.cornell,
                )
                if round_ == 0:
                    first = [a for _, a, _ in remote_eps]
            assert any(not torch.equal(a, b) for a, (_, b, _) in zip(first, remote_eps, strict=True))
        with pytest.raises(RuntimeError, match="closed"):
            next(workers.episodes(1, SEED))
    finally:
        env.close()


@pytest.mark.slow
def test_a_worker_error_is_one_line_and_closes_the_workers():
    """Weights that do not fit the workers' networks (a multi-line load_state_dict error in the worker) reach the
    caller as one line naming the worker; the workers are stopped."""
    cfg = compose_config(OVERRIDES)
    other = compose_config([*OVERRIDES, "algo.network.feature_dim=64"])
    env = make_pick_env(other, seed=SEED, selection="first", evaluation=True)
    try:
        agent = make_training_agent(other, env)
        workers = EvalWorkers(cfg, agent, workers=1, env_seed=SEED)
        with pytest.raises(RuntimeError) as err:
            list(workers.episodes(2, SEED))
        message = str(err.value)
        assert "\n" not in message and len(message) < 500
        assert message.startswith("evaluation worker 0: ValueError: Failed to update")
        assert not workers._procs
    finally:
        env.close()


@pytest.mark.slow
def test_worker_evaluation_of_work_orders_equals_in_process_evaluation():
    """Whole orders go to one worker (requests 0-2 of a tote on worker 0, 3-5 on worker 1, ...): each request's
    tote is the one the order's requests before it left, in the workers as in the training process."""
    torch.manual_seed(0)
    overrides = [*OVERRIDES, "catalogue=generated", "env=tote", "detector=oracle", "env.scene.n_boxes=8"]
    cfg = compose_config([*overrides, "env.scene.order_size=3", "env.scene.motions_per_request=1"])
    env = make_pick_env(cfg, seed=SEED, selection="first", evaluation=True)
    try:
        agent = make_training_agent(cfg, env)
        seen = {"local": [], "remote": []}

        def order_of(where):
            return lambda i, td: seen[where].append((int(td["request"]), int(td["motion"])))

        policy = make_eval_policy(agent)
        with EvalWorkers(cfg, agent, workers=2, env_seed=SEED) as workers:
            local, local_eps = _episodes(agent, env, 7)
            remote, remote_eps = _episodes(agent, env, 7, workers)
            evaluate(policy, env, 7, SEED, order_of("remote"), workers)
        evaluate(policy, env, 7, SEED, order_of("local"))
        assert seen["local"] == seen["remote"] and seen["local"][0] == (0, 0)
        assert [r for r, _ in seen["local"][:3]] == [0, 1, 2]  # a block of 3 requests x 1 attempt per seed
        for (_, a, o), (_, b, p) in zip(local_eps, remote_eps, strict=True):
            torch.testing.assert_close(a, b, rtol=0, atol=0)
            assert (o == p).all()
        assert (remote.successes, remote.reasons) == (local.successes, local.reasons)
    finally:
        env.close()
