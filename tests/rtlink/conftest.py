"""Robot servers for the link tests, and the planner's in-process reference scores.

``server`` has the robot's own miss limit (20 cycles) for the tests that expect a safety stop;
``tolerant_server`` stops only after 250 missed cycles in a row, for the tests that check what
happens when nothing should stop the robot (scores, 1 % loss, garbage): on a loaded shared machine
the scheduler alone can stall a process for 20 ms, and such a test must not fail because of it
(the benchmarks measure with the limit of 20). Both servers boot while the in-process reference
runs (each takes seconds to build its simulator).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from tests.rtlink.helpers import Server  # noqa: E402

#: the planner succeeds on both in-process (well clear of a tipping point)
SEEDS = (10001, 10002)
#: a force reflex at 3 N (no mating force, which must stay below it): the arm's first push trips it
REFLEX_KWARGS = ("force_limit:3.0", "latch_force:None")
#: 30-step episodes, for a freshly trained ResidualSAC (1.5 s of robot time an episode)
SHORT_KWARGS = ("horizon:30",)


@pytest.fixture(scope="session")
def _servers(tmp_path_factory):
    from embodied_algos.residual_sac.evaluation import evaluate_insertion

    tmp = tmp_path_factory.mktemp("robot_servers")
    extras = ((), ("--miss-limit", "250"), ("--env-kwargs", *REFLEX_KWARGS),
              ("--miss-limit", "250", "--env-kwargs", *SHORT_KWARGS))
    started = [Server(tmp, "RJ45", extra, wait=False) for extra in extras]
    try:
        reference = evaluate_insertion("planner", "embodied_envs/RJ45InsertionState-v0", {}, n_episodes=len(SEEDS),
                                       seed=SEEDS[0], algo="planner", out=None, progress=False)
        for srv in started:
            srv.wait()
        yield started, reference
    finally:
        for srv in started:
            srv.stop()


@pytest.fixture(scope="session")
def server(_servers):
    return _servers[0][0]


@pytest.fixture(scope="session")
def tolerant_server(_servers):
    return _servers[0][1]


@pytest.fixture(scope="session")
def reflex_server(_servers):
    """A server whose env has a 3 N force reflex."""
    return _servers[0][2]


@pytest.fixture(scope="session")
def short_server(_servers):
    """A tolerant server whose episodes last 30 policy steps (:data:`SHORT_KWARGS`)."""
    return _servers[0][3]


@pytest.fixture(scope="session")
def in_process(_servers):
    """``evaluate_insertion`` of the planner in-process on :data:`SEEDS`."""
    return _servers[1]
