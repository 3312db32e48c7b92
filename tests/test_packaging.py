"""The built wheel works on its own: package data (MJCF assets, Hydra configs) ships, entry points are declared.

The wheel is built from a copy of the sources (no ``build/`` or egg-info left in the checkout), unpacked, and used
from another folder with only the unpacked wheel and the environment's site-packages on the path (``python -S``:
no ``.pth`` files, so no editable install of the checkout either).
"""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "setup.py", "README.md", "conf", "pharmapick")

PROBE = """
import json
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import pharmapick
from pharmapick.analysis.evaluate import build_config
from pharmapick.resources import config_dir, repository_root
from pharmapick.sim.models import SuctionGripper
from pharmapick.sim.robots.gantry import Gantry
from pharmapick.training.config import register_configs
from pharmapick.training.run_outputs import git_sha

robot, gripper = Gantry(), SuctionGripper()
register_configs()
with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
    dcfg = compose(config_name="config", overrides=["algo=td3", "env=clutter"])
cfg = OmegaConf.to_object(dcfg)
heldout = build_config({"config": OmegaConf.to_container(dcfg, resolve=True)}, ["env=multi_drug_heldout"])
print(json.dumps({
    "package": pharmapick.__file__,
    "conf": str(config_dir()),
    "checkout": repository_root(),
    "git_sha": git_sha(),
    "gantry_xml": robot.file,
    "gantry_joints": robot.joints,
    "gripper_dof": gripper.dof,
    "algo": cfg.algo.name,
    "scene": cfg.env.scene.name,
    "heldout_scene": heldout.env.scene.name,
}))
"""


def _shipped(path: Path) -> bool:
    return path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc"


def _build_wheel(tmp_path: Path) -> Path:
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        elif path.is_file():
            shutil.copy2(path, src / name)
    cmd = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(tmp_path), src]
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    (wheel,) = tmp_path.glob("pharmapick-*.whl")
    return wheel


def test_unpacked_wheel_loads_the_gantry_and_composes_the_configs(tmp_path: Path) -> None:
    wheel = _build_wheel(tmp_path)
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        zf.extractall(tmp_path / "site")
        entry_points = [zf.read(n).decode() for n in names if n.endswith(".dist-info/entry_points.txt")]
    # every file of the package (sources and data such as sim/assets/*.xml) and every config, at the same paths
    package = {p.relative_to(ROOT).as_posix() for p in (ROOT / "pharmapick").rglob("*") if _shipped(p)}
    configs = {f"pharmapick/{p.relative_to(ROOT).as_posix()}" for p in (ROOT / "conf").rglob("*.yaml")}
    assert "pharmapick/sim/assets/gantry.xml" in package and "pharmapick/conf/env/clutter.yaml" in configs
    assert package <= names, sorted(package - names)
    assert configs <= names, sorted(configs - names)
    assert not any(n.startswith("conf/") for n in names)  # configs ship inside the package, not as a top-level folder
    for command in ("evaluate", "compare", "replay", "diagnose", "bench", "serve", "export"):
        assert any(f"pharmapick-{command} = pharmapick." in text for text in entry_points)

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path / "site"), *site.getsitepackages()])}
    proc = subprocess.run(
        [sys.executable, "-S", "-c", PROBE], cwd=elsewhere, env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    installed = tmp_path / "site" / "pharmapick"
    assert Path(out["package"]).parent == installed  # the wheel's copy, not the checkout
    assert out["conf"] == str(installed / "conf") and out["checkout"] is None
    assert out["git_sha"] == "unknown"  # no checkout: provenance leaves git out
    assert out["gantry_xml"] == str(installed / "sim" / "assets" / "gantry.xml")
    assert out["gantry_joints"] == [f"robot0_joint_{j}" for j in ("x", "y", "z", "yaw")] and out["gripper_dof"] == 1
    assert (out["algo"], out["scene"], out["heldout_scene"]) == ("td3", "clutter", "multi_drug_heldout")


def test_config_dir_of_the_checkout_is_the_top_level_conf() -> None:
    from pharmapick.resources import config_dir, repository_root

    assert config_dir() == ROOT / "conf" and repository_root() == ROOT


def test_config_dir_prefers_the_installed_copy_and_names_both_places_when_missing(tmp_path, monkeypatch) -> None:
    import pharmapick.resources as resources

    monkeypatch.setattr(resources, "_PACKAGE", tmp_path / "pharmapick")
    with pytest.raises(FileNotFoundError, match="configs are missing.*pharmapick/conf/config.yaml or .*/conf/config"):
        resources.config_dir()
    (tmp_path / "conf").mkdir()
    (tmp_path / "conf" / "config.yaml").write_text("seed: 0\n")
    assert resources.config_dir() == tmp_path / "conf" and resources.repository_root() is None  # no pyproject.toml
    (tmp_path / "pharmapick" / "conf").mkdir(parents=True)
    (tmp_path / "pharmapick" / "conf" / "config.yaml").write_text("seed: 0\n")
    assert resources.config_dir() == tmp_path / "pharmapick" / "conf"


@pytest.mark.parametrize("command", ["compare", "replay", "evaluate"])
def test_short_module_paths_still_run(command: str) -> None:
    proc = subprocess.run([sys.executable, "-m", f"pharmapick.{command}", "--help"], capture_output=True, text=True)
    assert proc.returncode == 0 and f"python -m pharmapick.{command}" in proc.stdout
