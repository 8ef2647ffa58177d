"""Shared fixtures.  Every rclpy process the tests start stays on loopback with its own domain."""

import os

import pytest

# loopback only, the nodes' middleware settings (ftc_ros.dds_env) for the in-process
# monitor too, and this session's own domain id
from ftc_ros.dds_env import watcher_env  # noqa: E402

watcher_env(os.environ)
os.environ.setdefault("MPLBACKEND", "Agg")


def pytest_configure(config):
    # `make test` runs these alone after the parallel pass: a realtime run judges wall-clock
    # timing, and beside the other worker's DDS test it saw false failures (commands late
    # and clamped, 1 run in 3 with the CPU busy)
    config.addinivalue_line("markers", "realtime: a 100 Hz wall-clock run; needs an idle machine")
    config.addinivalue_line("markers", "lab: a foreign plant in realtime (make test-lab)")


@pytest.fixture(scope="session")
def paper_params():
    from ftc_core.params import load
    here = os.path.dirname(__file__)
    return load(os.path.join(here, "..", "config", "paper_puma600.yaml"))


@pytest.fixture(scope="session")
def paper_run(paper_params):
    """The full 35 s paper scenario with the predictive law, run once per session."""
    from ftc_core.scenario import run_offline
    return run_offline(paper_params)
