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


def test_a_covered_request_moves_to_a_pack_nothing_lies_on():
    sizes = np.array([[0.10, 0.06, 0.03], [0.05, 0.03, 0.02], [0.08, 0.05, 0.03]])
    pos = np.array([[0.0, 0.0, 0.015], [0.01, 0.0, 0.041], [0.2, 0.0, 0.015]])  # slot 1 lies on slot 0
    yaws = np.zeros(3)
    rng = np.random.default_rng(0)
    assert scenes.uncovered_target(1, pos, sizes, yaws, rng) == 1  # the top pack stays requested
    assert scenes.uncovered_target(2, pos, sizes, yaws, rng) == 2
    assert {scenes.uncovered_target(0, pos, sizes, yaws, rng) for _ in range(20)} == {1, 2}
    every = np.array([[0.0, 0.0, 0.015], [0.0, 0.0, 0.015]])  # both overlap at the same height: neither covers
    assert scenes.uncovered_target(0, every, sizes[:2], np.zeros(2), rng) == 0
