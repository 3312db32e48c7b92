"""How the transforms are stacked on the simulation: sim -> perception (candidate regions) -> policy -> action map.

``make_perception_env`` returns ``TransformedEnv(PharmacyPickEnv, Compose(CandidateRegions, GraspActionMapping))``:
the policy sees ``observation`` (one candidate crop, [4, S, S]) plus all ``candidates`` for critic-argmax
selection, and acts with the paper's 6-d action in [-1, 1] that the action mapping turns into the world grasp
pose the simulation executes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from torchrl.envs import Compose, TransformedEnv

from pharmapick.envs.pick_env import PharmacyPickEnv, make_env
from pharmapick.perception.action_mapping import ActionMappingConfig
from pharmapick.perception.detectors import DepthDetector, DrugDescriptor, OracleDetector, OracleErrorModel
from pharmapick.perception.transforms import CandidateRegions, GraspActionMapping
from pharmapick.seeding import child_seeds
from pharmapick.sim.catalogue import Catalogue

DETECTORS = ("oracle", "depth")


@dataclass
class DetectorConfig:
    """Which detector finds the drugs and how wrong it is allowed to be."""

    name: str = "oracle"
    """'oracle' (instance segmentation + an error model standing in for YOLOv3) or 'depth' (OpenCV only)."""
    centre_px: float = 1.5
    """Oracle error model: centre jitter (pixels, std)."""
    scale: float = 0.05
    """Oracle error model: relative size error (std)."""
    angle_deg: float = 2.0
    """Oracle error model: angle error (degrees, std)."""
    miss_prob: float = 0.02
    """Oracle error model: probability that a box is not detected at all."""


@dataclass
class PerceptionConfig:
    """Candidate regions and action mapping (the paper's Eq. 1-6)."""

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    spacing_px: int = 10
    """A candidate every this many boundary pixels (the paper's 10)."""
    crop_size: int = 64
    """Side of each candidate crop as cut from the image (pixels)."""
    crop_pool: int = 2
    """Max-pool kernel applied to each crop when it is cut: the networks, the replay buffer and checkpoints see
    crop_size // crop_pool pixels (32 by default; the paper's encoder max-pools its input the same way)."""
    box_channels: bool = True
    """Append the four box-context channels to every crop (where the crop sits on the detected box, in action
    units; see perception/candidates.py). False gives the paper's plain RGB-D crop."""
    max_candidates: int = 32
    """Candidates per image are padded/truncated to this many."""
    selection: str = "random"
    """Training-time choice of the candidate the policy acts in: 'random' or 'first'."""
    depth_range_m: float = 0.01
    """nz maps to a depth offset of +- this around the measured depth (m)."""
    depth_offset_m: float = 0.01
    """Centre of the nz range relative to the measured depth (m, + = deeper). Equal to depth_range_m: a one-sided
    range that never aims above the measured surface (0.0 = the symmetric +-1 cm range, where negative nz
    stops the cup above the pack: the no_contact failures of docs/results.md)."""


# A flat top face under the scene's lights renders ~1.15x brighter than its configured colour (measured on
# the default scene; see tests/perception/test_sim_perception.py).
LABEL_GAIN = 1.15


def drug_descriptors(catalogue: Catalogue, gain: float = LABEL_GAIN) -> list[DrugDescriptor]:
    """Teach-in data for the depth detector: each drug's label colour as rendered, and its box size."""
    return [
        DrugDescriptor(rgb=tuple(np.clip(np.asarray(d.label_color) * gain, 0, 1)), size=d.size_m, name=d.name)
        for d in catalogue.drugs
    ]


def make_detector(cfg: DetectorConfig, catalogue: Catalogue, seed: int | None = None):
    """Build the configured detector; an unknown name lists the valid ones."""
    if cfg.name == "oracle":
        err = OracleErrorModel(
            centre_px=cfg.centre_px, scale=cfg.scale, angle_deg=cfg.angle_deg, miss_prob=cfg.miss_prob
        )
        return OracleDetector(error=err, seed=seed)
    if cfg.name == "depth":
        return DepthDetector(drug_descriptors(catalogue), table_from="geometry")
    raise ValueError(f"unknown detector {cfg.name!r}; valid detectors: {', '.join(DETECTORS)}")


def make_perception_env(
    scene="multi_drug",
    robot: str = "gantry",
    seed: int | None = None,
    perception: PerceptionConfig | None = None,
    base_env: PharmacyPickEnv | None = None,
    with_candidates: bool = True,
    with_image: bool = False,
    **env_overrides,
) -> TransformedEnv:
    """The simulation with the candidate-region and action-mapping transforms stacked on it.

    ``with_candidates`` keeps every candidate crop in the observation (needed to score them all, i.e. for
    critic-argmax selection at evaluation); ``with_image`` adds the whole-image observation [4, H, W] for
    methods that do not use candidates.
    """
    cfg = perception or PerceptionConfig()
    base = base_env if base_env is not None else make_env(scene, robot, seed=seed, **env_overrides)
    det_seed, sel_seed = child_seeds(seed, 2)
    detector = make_detector(cfg.detector, base.catalogue, seed=det_seed)
    regions = CandidateRegions(
        detector,
        spacing_px=cfg.spacing_px,
        crop_size=cfg.crop_size,
        crop_pool=cfg.crop_pool,
        box_channels=cfg.box_channels,
        max_candidates=cfg.max_candidates,
        selection=cfg.selection,
        seed=sel_seed,
        with_candidates=with_candidates,
        with_image=with_image,
    )
    mapping = GraspActionMapping(
        ActionMappingConfig(depth_range_m=cfg.depth_range_m, depth_offset_m=cfg.depth_offset_m)
    )
    return TransformedEnv(base, Compose(regions, mapping))
