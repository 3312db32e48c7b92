"""pharmapick training: ``python train.py algo=self_ddpg env=multi_drug`` (Hydra; ``--help`` lists the groups).

The Hydra shell of :func:`pharmapick.training.loop.train`, whose loop reads as the paper's Table 1 (self-learning
DDPG with detection constraints, T = 1 attempt per episode; the algorithm box is that module's docstring).

Overrides are checked before Hydra starts (one line, exit 2); ``train`` checks the composed config once more (a
launcher may compose what the first check did not see), and any error the run raises reaches the user as one line
and exit 2 too (with the traceback written into the run directory when it is not a user's setup error).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from pharmapick.training.command_line import one_line_errors, validate_or_exit


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(dcfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    # A multirun's failed job is recorded by the launcher, which runs the other jobs; a single run exits 2.
    with one_line_errors(run_dir, (".hydra", f"{hydra_cfg.job.name}.log"), exit=hydra_cfg.mode == RunMode.RUN):
        from pharmapick.training.loop import train  # after the overrides are checked: the simulator's imports

        cfg = OmegaConf.to_object(dcfg)  # a TrainConfig
        start = time.perf_counter()
        result = train(cfg, run_dir, overrides=list(hydra_cfg.overrides.task))
        if cfg.benchmark.tier is not None:  # experiment=benchmark/<tier>: the last checkpoint on fresh scenes
            from pharmapick.benchmark.protocol import fresh_evaluation

            fresh_evaluation(cfg, run_dir, hydra_cfg.runtime.choices["algo"], time.perf_counter() - start)
        return result.best_success


if __name__ == "__main__":
    validate_or_exit(sys.argv[1:], Path(__file__).parent / "conf")  # a bad override: one line, before any import
    from pharmapick.training.config import register_configs  # the schema Hydra composes conf/ against

    register_configs()
    main()
