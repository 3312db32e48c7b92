"""The policy on onnxruntime: the files of an export directory and :class:`OnnxGraspPlanner`, which plans with them.

``python -m pharmapick.export`` writes ``policy.onnx``, the graph of the evaluation policy's acting networks
(:meth:`~pharmapick.agents.inference.InferencePolicy.acting_networks`: ``candidates [K, C, S, S] -> (action [K, 6],
q [K])``, checked against the policy's own scoring), the learned detector's weights and graph, and the manifest.
:class:`OnnxGraspPlanner` (``GraspPlanner.from_export(DIR)``) runs the graph where the torch planner runs the policy;
its perception, ranking and action mapping are the torch planner's own (only ``score`` differs).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from pharmapick.deploy.pack import PolicySource
from pharmapick.deploy.planner import GraspPlanner
from pharmapick.perception.config import DetectorConfig
from pharmapick.perception.detector.model import ort_session, sha256_of

__all__ = ["DETECTOR_WEIGHTS", "MANIFEST", "POLICY_ONNX", "OnnxGraspPlanner"]

MANIFEST = "manifest.json"
POLICY_ONNX = "policy.onnx"
DETECTOR_WEIGHTS = "detector.pt"


class OnnxGraspPlanner(GraspPlanner):
    """:class:`~pharmapick.deploy.GraspPlanner` with the policy (and the learned detector) on onnxruntime."""

    def __init__(self, source: PolicySource, directory: Path, threads: int | None = None) -> None:
        self.directory = Path(directory)
        self.threads = int(threads or torch.get_num_threads())
        super().__init__(source, device="cpu", detector_runtime="onnxruntime")

    def _detector_config(self, runtime: str) -> DetectorConfig:
        cfg = super()._detector_config(runtime)
        if cfg.name == "learned":  # the exported weights and their ONNX graph, beside the manifest
            cfg.weights = str(self.directory / DETECTOR_WEIGHTS)
        return cfg

    def _load_policy(self, cfg: dict, state: dict) -> None:
        self.eval_networks = self.source.info["eval_networks"]  # the manifest's: the graph holds those networks
        self.session = ort_session(self.directory / POLICY_ONNX, self.threads)

    def score(self, crops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(actions [K, 6], Q [K]) from the ONNX graph."""
        x = np.ascontiguousarray(crops, dtype=np.float32)
        if len(x) == 0:
            return np.zeros((0, 6), np.float32), np.zeros(0, np.float32)
        action, q = self.session.run(None, {"candidates": x})
        return action, q

    def describe(self) -> dict:
        """What this planner is: the torch planner's description with the runtime and the export directory."""
        return {**super().describe(), "runtime": "onnxruntime", "origin": str(self.directory)}

    @classmethod
    def from_directory(cls, directory: str | Path, threads: int | None = None) -> OnnxGraspPlanner:
        """The planner of an export directory, its files checked against the manifest's sha256 first."""
        d = Path(directory)
        path = d / MANIFEST
        if not path.is_file():
            raise FileNotFoundError(f"{path} not found: an export directory is made by python -m pharmapick.export")
        try:
            manifest = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{path} is not valid JSON ({err.msg} at line {err.lineno})") from None
        missing = [k for k in ("files", "config", "eval_networks") if k not in manifest]
        if missing:
            raise ValueError(f"{path} lacks {', '.join(missing)}: not a manifest of python -m pharmapick.export")
        for name, digest in manifest["files"].items():
            f = d / name
            if not f.is_file():
                raise FileNotFoundError(f"{f} (listed in {path}) not found")
            if sha256_of(f) != digest:
                raise ValueError(f"{f} does not match the sha256 in {path}: the export is altered or half-copied")
        info = {k: v for k, v in manifest.items() if k != "config"}
        return cls(PolicySource(manifest["config"], {}, str(d), info), d, threads)
