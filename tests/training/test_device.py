"""trainer.device: auto is the CPU here and trains exactly as cpu; cuda without a GPU is refused; a learner's CPU
copy for the workers receives the learned weights after each batch."""

import types

import pytest
import torch
from tensordict import TensorDict
from train_helpers import train_in_process


def _weights(run_dir):
    from pharmapick.training.checkpoint import load_checkpoint

    state, _, _ = load_checkpoint(run_dir)
    return state["agent"]["loss"]


def test_auto_is_cpu_here_and_trains_as_cpu_does(tmp_path, tiny, tiny_run):
    if torch.cuda.is_available():
        pytest.skip("auto is cuda on this machine")
    train_in_process(tmp_path / "cpu", [*tiny, "trainer.device=cpu"])
    a, b = _weights(tiny_run), _weights(tmp_path / "cpu")  # tiny_run: the default, trainer.device=auto
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_cuda_without_a_gpu_is_one_line(tmp_path, tiny):
    from pharmapick.training.config import TrainerConfig
    from pharmapick.validation import first_violation

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    assert "torch sees no CUDA device here" in str(first_violation(TrainerConfig(device="cuda")))
    with pytest.raises(ValueError, match="trainer.device=cuda: torch sees no CUDA device here; use cpu or auto"):
        train_in_process(tmp_path / "r", [*tiny, "trainer.device=cuda"])
    assert not (tmp_path / "r").exists()


def test_a_learner_off_the_cpu_reaches_the_workers_through_its_cpu_copy():
    """Synchronous collection with a behaviour copy (what a cuda learner gets): after each batch's updates the copy
    holds the learner's weights and the collector is told to pass them on."""
    from tensordict.nn import TensorDictModule

    from pharmapick.training.collection import CollectedBatches, behaviour_policy

    policy = TensorDictModule(torch.nn.Linear(3, 2), in_keys=["observation"], out_keys=["action"])
    behaviour = behaviour_policy(policy)
    sent = []
    collector = types.SimpleNamespace(update_policy_weights_=lambda: sent.append(1))
    batches = CollectedBatches(collector, policy, behaviour, overlapped=False)
    with torch.no_grad():
        policy.module.weight.add_(1.0)
    batches.learned()
    assert sent == [1]
    assert (TensorDict.from_module(behaviour) == TensorDict.from_module(policy)).all()
    assert behaviour.module.weight.data_ptr() != policy.module.weight.data_ptr()
