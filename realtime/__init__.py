"""From simulation to a device: a soft real-time loop, a device interface, safety, a log.

One concept per module; this package imports ``rbc`` and ``estimators`` only (laws arrive
as :class:`rbc.control.ControlLaw` objects):

* :mod:`realtime.protocol` — the local wire protocol (UDP on 127.0.0.1; NumPy + stdlib);
* :mod:`realtime.interface` — :class:`DeviceInterface` and :class:`DeviceReading`;
* :mod:`realtime.link` — :class:`DeviceLink`, the loop's end of the protocol;
* :mod:`realtime.device_server` — the device's end: a clocked server around a backend;
* :mod:`realtime.sim_device` — the simulated device (any plant, in its own process);
* :mod:`realtime.osl_bridge` / :mod:`realtime.bridge` — the Open Source Leg SDK bridge
  (its own process and environment) and the loop's starter for it;
* :mod:`realtime.clock` — the shared clock, deadlines, GC pause, affinity, priority;
* :mod:`realtime.safety` — :class:`SafetySupervisor`;
* :mod:`realtime.flight_log` / :mod:`realtime.log_writer` — the Parquet flight log and
  its writer process;
* :mod:`realtime.tap` — the latest state for a viewer process;
* :mod:`realtime.loop` — :func:`run_loop`, the scheduler;
* :mod:`realtime.stages` — what a loop tick computes (on :class:`rbc.tick.ControlTick`) and
  where its numbers go;
* :mod:`realtime.inprocess` — a virtual clock and an in-process device: the loop without
  real time;
* :mod:`realtime.session` — :func:`run_session` (start to safe stop) and its summary.

Names are imported lazily (PEP 562), so that ``python -m realtime.osl_bridge`` in the SDK's
environment (NumPy < 2, no Pinocchio) loads the protocol without the rest.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "DeviceInterface": "realtime.interface",
    "DeviceLink": "realtime.link",
    "DeviceReading": "realtime.interface",
    "DeviceStall": "realtime.sim_device",
    "FlightLog": "realtime.flight_log",
    "LoopConfig": "realtime.loop",
    "SafetyConfig": "realtime.safety",
    "SafetySupervisor": "realtime.safety",
    "SessionResult": "realtime.session",
    "SimulatedDeviceSpec": "realtime.sim_device",
    "StateTap": "realtime.tap",
    "Summary": "realtime.session",
    "read_metadata": "realtime.flight_log",
    "run_loop": "realtime.loop",
    "run_session": "realtime.session",
    "start_simulated_device": "realtime.sim_device",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    """Import ``name`` from its module on first use."""
    if name not in _EXPORTS:
        raise AttributeError(f"module 'realtime' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
