"""Shared fixtures of the test suite, and the ``slow`` mark (run with ``--run-slow``).

Fixtures (session-scoped: built once, never modified by a test):

* ``leg_model`` — the prosthesis :class:`~rbc.model.RobotModel` from the shipped URDF;
* ``belt_contact`` — the paper's treadmill belt under its foot;
* ``gait_reference`` — the default blended gait reference (4 strides, 4.8 s);
* ``short_gait_reference`` — the same with 1 stride (1.2 s), for the short runs.
"""

from __future__ import annotations

import pytest

from tests.utils import belt, leg


def pytest_addoption(parser: pytest.Parser) -> None:
    """``--run-slow``: also run the tests marked ``slow`` (minutes, not seconds)."""
    parser.addoption(
        "--run-slow", action="store_true", default=False, help="also run tests marked slow"
    )


def pytest_configure(config: pytest.Config) -> None:
    """Register the ``slow`` mark."""
    config.addinivalue_line("markers", "slow: a long run, skipped unless --run-slow is given")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip the ``slow`` tests unless ``--run-slow`` is given."""
    if config.getoption("--run-slow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --run-slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def leg_model():
    """The prosthesis model from the shipped URDF."""
    return leg()


@pytest.fixture(scope="session")
def belt_contact(leg_model):
    """The paper's treadmill belt under the leg's foot."""
    return belt(leg_model)


@pytest.fixture(scope="session")
def gait_reference():
    """The default gait reference: 4 strides blended from x_initial (4.8 s)."""
    from robots.prosthesis.reference import blended_reference

    return blended_reference()


@pytest.fixture(scope="session")
def short_gait_reference():
    """The gait reference with 1 stride (1.2 s)."""
    from robots.prosthesis.reference import blended_reference

    return blended_reference(strides=1)
