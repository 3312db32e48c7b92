"""A/B timing of one learner update across checkouts (the figures of docs/results.md section 4).

Works against any version of pharmapick: the algorithm classes (``agent.adapt_noise`` + ``agent.update``, one
learner step of train.py) or the older ``make_agent(name, AgentConfig())`` + ``update(agent, batch)``:

    git worktree add /tmp/old 6c63035
    PYTHONPATH=/tmp/old python docs/bench/update_ab.py self_ddpg 4 64   # old code, its 4x64x64 crops
    python docs/bench/update_ab.py self_ddpg 8 32                       # this code, 8x32x32 crops

Prints one JSON line: the median ms of 40 updates (after 10 untimed) on fixed random batches of 64, one thread.
Run the two alternately on the same machine and compare the ratio: absolute figures on a shared machine drift.
"""

import json
import sys
import time

import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded

import pharmapick
import pharmapick.agents as agents

torch.set_num_threads(1)
algo, C, S = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
specs = Composite(observation=Unbounded(shape=(C, S, S))), Bounded(-1, 1, (6,))
if hasattr(agents, "algo_config"):  # one class per algorithm
    cfg = agents.algo_config(algo)
    cfg.noise.seed = 0
    agent = agents.make_agent(cfg, *specs)

    def update(agent, b):
        if "train/sigma" not in agent.update(b):  # versions whose update did not include the noise step
            agent.adapt_noise(b)

else:  # one function per algorithm
    cfg = agents.AgentConfig()
    cfg.noise.seed = 0
    agent = agents.make_agent(algo, cfg, *specs)
    update = agents.update
B = 64
g = torch.Generator().manual_seed(0)


def batch() -> TensorDict:
    td = TensorDict(
        {
            "observation": torch.rand(B, C, S, S, generator=g),
            "action": torch.rand(B, 6, generator=g) * 2 - 1,
            ("next", "reward"): torch.randn(B, 1, generator=g).sign(),
            ("next", "done"): torch.ones(B, 1, dtype=torch.bool),
            ("next", "terminated"): torch.ones(B, 1, dtype=torch.bool),
        },
        batch_size=[B],
    )
    td["next", "observation"] = td["observation"]
    return td


batches = [batch() for _ in range(50)]
for b in batches[:10]:
    update(agent, b.clone())
times = []
for b in batches[10:]:
    b = b.clone()
    t = time.perf_counter()
    update(agent, b)
    times.append(time.perf_counter() - t)
times.sort()
print(json.dumps({"code": pharmapick.__file__, "algo": algo, "crop": [C, S, S], "update_ms": 1000 * times[20]}))
