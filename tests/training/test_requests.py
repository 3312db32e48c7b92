"""Requests of several attempts (``scene.motions_per_request``) as evaluation counts them: fulfilled at the first
success, unfulfilled after a wrong pack dispensed, after their last attempt, or when the next request starts."""

import pytest

from pharmapick.stats import wilson_interval
from pharmapick.training.evaluation import RequestTally


def _tally(attempts, max_motions=3):
    tally = RequestTally(max_motions)
    for motion, success, reason in attempts:
        tally.add(motion, success, reason)
    return tally


def test_a_request_is_fulfilled_at_its_first_success_and_counts_its_attempts():
    t = _tally([(0, True, "success"), (0, False, "tilted"), (1, True, "success"), (0, False, "not_lifted")])
    assert (t.requests, t.fulfilled, t.motions_fulfilled, t.open) == (2, 2, 3, 1)  # the last one is still open
    m = t.metrics()
    assert m["eval/fulfilled_rate"] == 1.0 and m["eval/motions_per_fulfilled"] == 1.5
    assert (m["eval/fulfilled_ci95_low"], m["eval/fulfilled_ci95_high"]) == pytest.approx(wilson_interval(2, 2))


def test_a_request_ends_unfulfilled_after_its_last_attempt_a_wrong_pack_or_a_new_scene():
    spent = [(0, False, "tilted"), (1, False, "tilted"), (2, False, "weak_force")]
    wrong = [(0, False, "wrong_drug")]  # dispensed: the request is over, never tried again
    nothing = [(0, False, "target_occluded")]  # nothing to attempt: another look sees the same
    cut = [(0, False, "not_lifted"), (0, True, "success")]  # the next attempt is another request's first
    t = _tally(spent + wrong + nothing + cut)
    assert (t.requests, t.fulfilled, t.open) == (5, 1, 0)
    assert t.metrics()["eval/fulfilled_rate"] == 0.2


def test_one_attempt_per_request_is_one_request_per_attempt():
    t = _tally([(0, True, "success"), (0, False, "tilted"), (0, True, "success")], max_motions=1)
    assert (t.requests, t.fulfilled, t.open) == (3, 2, 0)


def test_robot_seconds_are_every_attempt_s_motion_over_the_fulfilled_requests():
    """A failed attempt's motion is part of what its request cost; a request with no motion costs none."""
    tally = RequestTally(3)
    for motion, success, reason, seconds in [
        (0, False, "tilted", 0.8),
        (1, True, "success", 1.2),
        (0, False, "target_occluded", 0.0),
        (0, True, "success", 1.0),
    ]:
        tally.add(motion, success, reason, seconds)
    assert tally.robot_s == pytest.approx(3.0)
    assert tally.metrics()["eval/robot_s_per_fulfilled"] == pytest.approx(1.5)
