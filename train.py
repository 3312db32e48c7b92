"""pharmapick training: ``python train.py algo=self_ddpg env=multi_drug`` (Hydra; ``--help`` lists the groups).

The Hydra shell of :func:`pharmapick.training.loop.train`, where the loop reads as the paper's Table 1
(self-learning DDPG with detection constraints, T = 1 attempt per episode):

    for each batch of grasp attempts:
        s  <- candidate region crops of the requested drug          (perception transforms on the sim)
        a  <- mu~(s): actor with (adaptive parameter-space) noise   (Eq. 10-12)
        r  <- +1 / -1 from the force-checked lift                   (the simulated suction pick)
        store (s, a, r, s') in the experience pool
        sample the pool: critic on the TD target (Eq. 7-8), actor by the deterministic policy gradient,
        soft target updates (Eq. 9), sigma adapted to the action-space distance
    evaluate deterministically (critic-argmax candidate), checkpoint

Overrides are checked before Hydra starts (one line, exit 2), the composed config once more inside the job (a
launcher may compose what the first check did not see), and any error the run raises reaches the user as one line
and exit 2 too (with the traceback written into the run directory when it is not a user's setup error).
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from pharmapick.training.command_line import one_line_errors, validate_or_exit
from pharmapick.training.config import TrainConfig, register_configs

register_configs()


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(dcfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    with one_line_errors(run_dir, (".hydra", f"{hydra_cfg.job.name}.log")):
        cfg: TrainConfig = OmegaConf.to_object(dcfg)
        from pharmapick.training.loop import train  # after the overrides are checked: the simulator's imports

        return train(cfg, run_dir, config=dcfg, overrides=list(hydra_cfg.overrides.task)).best_success


if __name__ == "__main__":
    validate_or_exit(sys.argv[1:], Path(__file__).parent / "conf")
    main()
