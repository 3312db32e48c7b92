"""A/B timing of one learner update across checkouts (the figures of docs/results.md section 4).

Works against any version of pharmapick that has ``pharmapick.agents.make_agent`` and ``update``:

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
from pharmapick.agents import AgentConfig, make_agent, update

torch.set_num_threads(1)
algo, C, S = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
cfg = AgentConfig()
cfg.noise.seed = 0
agent = make_agent(algo, cfg, Composite(observation=Unbounded(shape=(C, S, S))), Bounded(-1, 1, (6,)))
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
