"""From a trained checkpoint to a robot: the grasp planner (:class:`GraspPlanner`), camera frames from files
(:mod:`~pharmapick.deploy.frames`), coded stock's sensor image and tote manifest (:mod:`~pharmapick.deploy.coded`),
policy packs (:mod:`~pharmapick.deploy.pack`), the policy on onnxruntime
(:class:`~pharmapick.deploy.planner.OnnxGraspPlanner`), the inference server (:mod:`~pharmapick.deploy.server`,
``pharmapick-serve``) and ``python -m pharmapick.deploy plan|pack|frames``.

Importing it imports neither robosuite nor MuJoCo, nor pharmapick's env or simulation modules (only the catalogue's
data modules under ``pharmapick.sim``, which need no simulator): tested with both hidden. Only ``python -m
pharmapick.deploy frames`` (renders frames from the simulated cell) needs the simulator.
"""

from pharmapick.deploy.coded import SensorImage, tote_catalogue
from pharmapick.deploy.frames import CameraFrame, load_frame, resize_frame, save_frame
from pharmapick.deploy.planner import Grasp, GraspPlanner, Plan

__all__ = [
    "CameraFrame",
    "Grasp",
    "GraspPlanner",
    "Plan",
    "SensorImage",
    "load_frame",
    "resize_frame",
    "save_frame",
    "tote_catalogue",
]
