"""Rendered frames of the shipped policy's own cell (the simulator renders them; the planner never sees it): the
session fixtures; the helpers are deploy_helpers.py's."""

import pytest
from deploy_helpers import (  # noqa: F401
    CODED,
    FRAME_KEYS,
    coded_config,
    coded_pack,
    finite,
    plan_args,
    render_coded_frames,
    render_frames,
)


@pytest.fixture(scope="session")
def planner():
    from pharmapick.deploy import GraspPlanner

    return GraspPlanner.from_pretrained()


@pytest.fixture(scope="session")
def frames(planner) -> list[dict]:
    """12 frames with the evaluation episode's choice on each, acted by the planner's own inference policy."""
    return render_frames(planner.source.config, 12, 9_200_000, policy=planner.policy)


@pytest.fixture(scope="session")
def exported(planner, tmp_path_factory):
    """The shipped pack exported once per session."""
    from pharmapick.deploy.pack import pretrained_dir
    from pharmapick.export import export

    out = tmp_path_factory.mktemp("export")
    export(pretrained_dir(), out)
    return out


@pytest.fixture(scope="session")
def coded_planner(planner):
    """A planner of coded stock: the shipped policy's networks with the coded tote's config (the networks do not
    depend on the catalogue; identity comes from the codes), the env of that config acting with the same networks."""
    from pharmapick.deploy import GraspPlanner
    from pharmapick.deploy.pack import PolicySource

    source = planner.source
    return GraspPlanner(PolicySource(coded_config(source.config), source.agent_state, source.origin, source.info))


@pytest.fixture(scope="session")
def coded_frames(coded_planner) -> list[dict]:
    """6 frames of the coded tote with the evaluation episode's choice on each."""
    return render_coded_frames(coded_planner.source.config, 6, 9_500_000, coded_planner.policy)
