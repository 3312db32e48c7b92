"""Perception's settings and its detector registry, simulator-free (the planner in :mod:`pharmapick.deploy` builds
its perception from them without importing robosuite or MuJoCo).

:class:`PerceptionConfig` (candidate regions and the action mapping's ranges) and :class:`DetectorConfig` are the
``perception`` node of the training config; detectors are looked up by name in :data:`DETECTORS` (adding one is one
function decorated with :func:`register_detector`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, fields, replace

import numpy as np

from pharmapick.perception.action_mapping import ActionMappingConfig
from pharmapick.perception.detectors import (
    LEARNED_RUNTIMES,
    DepthDetector,
    DrugDescriptor,
    Frame,
    OracleDetector,
    OracleErrorModel,
)
from pharmapick.perception.regions import crop_pool_problem
from pharmapick.perception.transforms import SELECTIONS, CandidateRegions
from pharmapick.sim.catalogue import Catalogue
from pharmapick.validation import Violation, setting

__all__ = [
    "DETECTORS",
    "DetectorConfig",
    "PerceptionConfig",
    "drug_descriptors",
    "make_detector",
    "register_detector",
]


@dataclass
class DetectorConfig(OracleErrorModel):
    """Which detector finds the drugs and how wrong it is allowed to be (the oracle's error model fields)."""

    name: str = setting("oracle", choices=lambda: tuple(DETECTORS))
    """'oracle' (instance segmentation + an error model standing in for YOLOv3), 'depth' (OpenCV only) or
    'learned' (a network trained on the simulator's renders, perception/detector/model.py: no simulator state)."""
    weights: str | None = setting(None, path="file", suffix=".pt")
    """The learned detector's weights (a .pt with its .json beside it); null: the shipped default in
    pharmapick/perception/detector/weights/: learned_detector.pt (the paper's drugs), with printed codes the
    class-agnostic learned_detector_agnostic.pt, in the tote learned_detector_tote.pt (the full picture). Other
    detectors ignore it."""
    runtime: str = setting("auto", choices=LEARNED_RUNTIMES)
    """How the learned detector runs: auto (onnxruntime where the weights' ONNX export lies beside them, made by
    python -m pharmapick.perception.detector.export; torch otherwise), torch, or onnxruntime (an error without the
    export). The two give the same detections (outputs within 1e-5); onnxruntime is ~1 ms faster per image."""

    def error_model(self) -> OracleErrorModel:
        """The oracle's error model with these settings."""
        return _as(OracleErrorModel, self)


@dataclass
class PerceptionConfig(ActionMappingConfig):
    """Candidate regions and action mapping (the paper's Eq. 1-6); the action mapping's ranges (depth_range_m,
    depth_offset_m, footprint_scale, size_range, angle_range) are ActionMappingConfig's fields and defaults."""

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    spacing_px: int = setting(10, ge=1)
    """A candidate every this many boundary pixels (the paper's 10)."""
    crop_size: int = setting(64, ge=1)
    """Side of each candidate crop as cut from the image (pixels)."""
    crop_pool: int = setting(2, ge=1)
    """Max-pool kernel applied to each crop when it is cut: the networks, the replay buffer and checkpoints see
    crop_size // crop_pool pixels (32 by default; the paper's encoder max-pools its input the same way)."""
    box_channels: bool = True
    """Append the four box-context channels to every crop (where the crop sits on the detected box, in action
    units; see perception/regions.py). False gives the paper's plain RGB-D crop."""
    max_candidates: int = setting(32, ge=1)
    """Candidates per image are padded/truncated to this many."""
    selection: str = setting("random", choices=SELECTIONS)
    """Training-time choice of the candidate the policy acts in: 'random' or 'first'."""
    identify_by_appearance: bool = True
    """With printed codes: where no code of the requested SKU reads, choose its pack by appearance against the
    tote's manifest (perception/identity.py); the scanner's code still decides what is dispensed. False: by code
    only (such requests end code_unread)."""

    def constraints(self) -> Iterator[Violation]:
        """The crop pool divides the crop."""
        problem = crop_pool_problem(self.crop_size, self.crop_pool)
        if problem is not None:
            yield Violation("crop_pool", self.crop_pool, problem)

    def action_mapping(self) -> ActionMappingConfig:
        """The action mapping's ranges from this config."""
        return _as(ActionMappingConfig, self)

    def candidate_regions(
        self,
        detector: Detector,
        *,
        selection: str | None = None,
        seed: int = 0,
        with_candidates: bool = True,
        with_image: bool = False,
        packs: int | None = None,
    ) -> CandidateRegions:
        """The candidate-region transform these settings describe, around ``detector`` (``selection``: this
        config's by default) for scenes of up to ``packs`` packs (None: not known); the env's perception stack and
        the grasp planner both build it here."""
        return CandidateRegions(
            detector,
            spacing_px=self.spacing_px,
            crop_size=self.crop_size,
            crop_pool=self.crop_pool,
            box_channels=self.box_channels,
            max_candidates=self.max_candidates,
            selection=self.selection if selection is None else selection,
            seed=seed,
            with_candidates=with_candidates,
            with_image=with_image,
            max_detections=max_detections_for(packs),
        )


def max_detections_for(packs: int | None) -> int:
    """Detections perception keeps per frame for scenes of ``packs`` packs: all of them and some to spare (a pack
    split in two, false detections), at least 16 (a tote's 24 packs were cut to the 16 largest before)."""
    return max(16, int(packs or 0) + 8)


def _as(cls, cfg):
    """An instance of dataclass `cls` with `cfg`'s values of cls's fields (cfg is a subclass instance)."""
    return cls(**{f.name: getattr(cfg, f.name) for f in fields(cls)})


# A flat top face under the scene's lights renders ~1.15x brighter than its configured colour (measured on
# the default scene; see tests/perception/test_sim_perception.py).
LABEL_GAIN = 1.15


def drug_descriptors(catalogue: Catalogue, gain: float = LABEL_GAIN) -> list[DrugDescriptor]:
    """Teach-in data for the depth detector: each drug's label colour as rendered, and its box size."""
    return [
        DrugDescriptor(rgb=tuple(np.clip(np.asarray(d.label_color) * gain, 0, 1)), size=d.size_m, name=d.name)
        for d in catalogue.drugs
    ]


Detector = Callable[[Frame], list]
"""What ``CandidateRegions`` calls: ``detector(frame) -> list of detections`` (boxes with a drug and a confidence)."""
DetectorBuilder = Callable[[DetectorConfig, Catalogue, int | None], Detector]
"""(config, the scene's catalogue, seed) -> a detector."""

DETECTORS: dict[str, DetectorBuilder] = {}
"""Registered detectors by name, in registration order (filled by :func:`register_detector`)."""


def register_detector(name: str) -> Callable[[DetectorBuilder], DetectorBuilder]:
    """Function decorator: enter a detector builder in :data:`DETECTORS` under ``name``."""

    def enter(build: DetectorBuilder) -> DetectorBuilder:
        DETECTORS[name] = build
        return build

    return enter


def make_detector(
    cfg: DetectorConfig, catalogue: Catalogue, seed: int | None = None, layout: str | None = None
) -> Detector:
    """Build the configured detector for a scene of ``layout`` (the scene config's; None: not known); an unknown
    name lists the valid ones."""
    build = DETECTORS.get(cfg.name)
    if build is None:
        raise ValueError(f"unknown detector {cfg.name!r}; valid detectors: {', '.join(DETECTORS)}")
    if cfg.name == "learned" and cfg.weights is None:  # the shipped weights for this catalogue and scene
        from pharmapick.perception.detector.model import default_weights_for

        cfg = replace(cfg, weights=str(default_weights_for(catalogue.coded, layout)))
    return build(cfg, catalogue, seed)


@register_detector("oracle")
def _oracle(cfg: DetectorConfig, catalogue: Catalogue, seed: int | None) -> OracleDetector:
    return OracleDetector(error=cfg.error_model(), seed=seed)


@register_detector("depth")
def _depth(cfg: DetectorConfig, catalogue: Catalogue, seed: int | None) -> DepthDetector:
    return DepthDetector(drug_descriptors(catalogue), table_from="geometry")


@register_detector("learned")
def _learned(cfg: DetectorConfig, catalogue: Catalogue, seed: int | None) -> Detector:
    from pharmapick.perception.detector.model import LearnedDetector, default_weights_for  # only when chosen

    weights = cfg.weights
    if weights is None:  # make_detector resolves it for the scene; a direct call: not known
        weights = str(default_weights_for(catalogue.coded))
    detector = LearnedDetector.from_weights(weights, n_drugs=len(catalogue), runtime=cfg.runtime)
    if detector.agnostic and not catalogue.coded:
        raise ValueError(
            f"perception.detector.weights={weights}: class-agnostic weights name no drug; they need packs with printed "
            "codes (catalogue=generated)"
        )
    return detector
