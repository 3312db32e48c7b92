"""Scene sampling: a layout that does not fit is drawn again, never a crash; layouts that fit are unchanged."""

from __future__ import annotations

import numpy as np
import pytest

import pharmapick.sim.scenes as scenes
from pharmapick.sim.catalogue import Catalogue
from pharmapick.sim.scenes import SceneConfig, sample_placement

MULTI = SceneConfig(
    name="multi_drug",
    n_boxes=4,
    distinct=True,
    x_range=(-0.12, 0.12),
    y_range=(-0.12, 0.12),
    yaw_range=(-np.pi, np.pi),
    min_gap=0.01,
    target="random",
)


def test_a_layout_that_does_not_fit_is_drawn_again():
    # Evaluation scene 7003905 of multi_drug: the first three boxes leave no room for the fourth (this crashed a
    # 10,000-episode evaluation before layouts were redrawn).
    placement = sample_placement(MULTI, Catalogue(), np.random.default_rng([7003905, 0]), 0.8)
    assert len(placement.drugs) == 4 and np.isfinite(placement.positions).all()


def test_layouts_that_fit_first_time_are_unchanged(monkeypatch):
    def draw(seed, restarts):
        monkeypatch.setattr(scenes, "_scatter", lambda *a: original(*a, restarts=restarts))
        p = sample_placement(MULTI, Catalogue(), np.random.default_rng([seed, 0]), 0.8)
        return p.positions, p.yaws, p.drugs, p.target_slot

    original = scenes._scatter
    for seed in range(40):
        one, many = draw(seed, 1), draw(seed, 50)
        np.testing.assert_array_equal(one[0], many[0])
        assert one[2:] == many[2:]


def test_an_impossible_scene_is_a_clear_error():
    crowded = SceneConfig(name="crowded", n_boxes=6, distinct=False, x_range=(-0.03, 0.03), y_range=(-0.03, 0.03))
    with pytest.raises(ValueError, match=r"could not place 6 boxes .* layouts tried\); widen the ranges"):
        sample_placement(crowded, Catalogue(), np.random.default_rng(0), 0.8)
