"""``--device-integrator``: the simulated device's integrator, from the command to its spec."""

from __future__ import annotations

import pytest

from app.cli import realtime as command
from app.realtime import RealtimeSpec
from realtime.sim_device import DEVICE_METHODS
from robots.prosthesis import realtime as leg_realtime


@pytest.mark.parametrize("method", DEVICE_METHODS)
def test_every_device_integrator_reaches_the_spec(method):
    args = leg_realtime.build_parser().parse_args(["--device-integrator", method])
    spec = command.realtime_spec(args)
    assert spec.device_integrator == method and spec.problems() == []


def test_default_is_the_fixed_step_device():
    args = leg_realtime.build_parser().parse_args([])
    assert (
        command.realtime_spec(args).device_integrator == "fixed" == RealtimeSpec().device_integrator
    )


def test_bad_integrator_or_backend_is_one_line_each():
    (bad,) = RealtimeSpec(device_integrator="Euler").problems()
    assert "'Euler'" in bad and all(repr(m) in bad for m in DEVICE_METHODS)
    assert RealtimeSpec(backend="osl", device_integrator="RK45").problems() == [
        "device_integrator needs backend 'sim'"
    ]
    with pytest.raises(SystemExit):
        leg_realtime.build_parser().parse_args(["--device-integrator", "Euler"])
