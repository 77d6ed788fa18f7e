"""Robot servers for the link tests (each takes seconds to build its simulator; both start at once).

``server`` has the robot's own miss limit (20 cycles) for the tests that expect a safety stop;
``tolerant_server`` stops only after 250 missed cycles in a row, for the tests that check what
happens when nothing should stop the robot (scores, 1 % loss, garbage): on a loaded shared machine
the scheduler alone can stall a process for 20 ms, and such a test must not fail because of it
(the benchmarks measure with the limit of 20).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from tests.rtlink.helpers import Server  # noqa: E402


@pytest.fixture(scope="session")
def _servers(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("robot_servers")
    started = Server.start_many(tmp, [(), ("--miss-limit", "250")])
    yield started
    for srv in started:
        srv.stop()


@pytest.fixture(scope="session")
def server(_servers):
    return _servers[0]


@pytest.fixture(scope="session")
def tolerant_server(_servers):
    return _servers[1]
