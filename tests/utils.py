"""Shared helpers for the numerical tests."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

import urdf
from rbc.contact import PlaneContact
from rbc.control import ControlOutput
from rbc.device import OSL, Spike, StuckEncoder
from rbc.model import RobotModel
from robots.prosthesis.parameters import NOMINAL

LEG_URDF = urdf.path("prosthesis")

#: The public robot descriptions of the test set (tests/fixtures/urdf/SOURCES.md).
PUBLIC_URDF = Path(__file__).resolve().parent / "fixtures" / "urdf"


def run_module(
    module: str, *args: str, timeout: float = 120, env: dict | None = None
) -> subprocess.CompletedProcess:
    """``python -m module args...`` in a real subprocess, its stdout and stderr captured as text."""
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def relative_error(actual: np.ndarray, expected: np.ndarray) -> float:
    """Max |actual − expected| / max(max |expected|, 1e-300): a norm-wise relative error."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    scale = max(float(np.max(np.abs(expected), initial=0.0)), 1e-300)
    return float(np.max(np.abs(actual - expected), initial=0.0)) / scale


def assert_close(actual: np.ndarray, expected: np.ndarray, rtol: float, what: str = "") -> None:
    """Assert a norm-wise relative error of at most ``rtol`` (exact zeros must match exactly)."""
    expected = np.asarray(expected, dtype=float)
    if not np.any(expected):
        np.testing.assert_array_equal(np.asarray(actual), expected, err_msg=what)
        return
    err = relative_error(actual, expected)
    assert err <= rtol, f"{what}: relative error {err:.3e} > {rtol:.1e}"


def leg() -> RobotModel:
    """The prosthesis model from the shipped URDF."""
    return RobotModel.from_urdf(LEG_URDF)


def belt(robot: RobotModel) -> PlaneContact:
    """The paper's treadmill belt under the leg's foot."""
    return PlaneContact(robot, "foot", -NOMINAL.S_z, NOMINAL.k_b, NOMINAL.beta)


def random_leg_states(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Random positions (count, 3) and velocities (count, 3) of the leg, half in contact."""
    q = np.column_stack(
        [
            rng.uniform(-0.05, 0.12, count),  # hip slide [m]
            rng.uniform(0.6, 2.5, count),  # thigh from horizontal [rad]
            rng.uniform(-0.2, 1.8, count),  # knee [rad]
        ]
    )
    v = rng.normal(0.0, [0.5, 4.0, 8.0], (count, 3))
    return q, v


#: The CAREX benchmark matrices (tests/fixtures/carex/README.md: source and licence).
CAREX = Path(__file__).parent / "fixtures" / "carex"


def load_carex(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, Q, R) of case k (1–20) of the CAREX collection (tests/fixtures/carex/README.md)."""
    with np.load(CAREX / f"carex_{k:02d}.npz") as data:
        return data["A"], data["B"], data["Q"], data["R"]


def independent_residual(A, B, Q, R, X) -> float:
    """‖AᵀX + XA − XSX + Q‖_F / max(‖Q‖_F, ‖AᵀX + XA‖_F, ‖XSX‖_F), S = BR⁻¹Bᵀ.

    Computed here with numpy, independently of ``controllers.riccati`` (for the tests and
    ``bench/bench_riccati.py``). A, (n, n); B, (n, m); Q, X, (n, n); R, (m, m).
    """
    S = B @ np.linalg.solve(R, B.T)
    lyap = A.T @ X + X @ A
    xsx = X @ S @ X
    scale = max(np.linalg.norm(Q), np.linalg.norm(lyap), np.linalg.norm(xsx))
    return float(np.linalg.norm(lyap - xsx + Q) / scale)


#: Inertia [kg m²] and damping [N m s] of the stiff test joint: relaxation in 0.1 µs.
INERTIA, DAMPING = 1e-6, 10.0

#: A one-joint rotor whose velocity relaxes in INERTIA / DAMPING = 0.1 µs (a stiff plant).
STIFF_URDF = f"""<robot name="stiff">
  <link name="base"><inertial><mass value="1"/>
    <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="rotor"><inertial><mass value="0.001"/>
    <inertia ixx="{INERTIA}" iyy="{INERTIA}" izz="{INERTIA}" ixy="0" ixz="0" iyz="0"/>
  </inertial></link>
  <joint name="spin" type="continuous"><parent link="base"/><child link="rotor"/>
    <axis xyz="0 0 1"/><limit effort="1" velocity="10"/><dynamics damping="{DAMPING}"/>
  </joint>
</robot>
"""


class HeldEffort:
    """A law that always commands the same effort (for an exact solution)."""

    def __init__(self, tau: float) -> None:
        self.tau = np.array([tau])
        self.effort_limit = np.array([np.inf])
        self.recoveries = 0

    def reset(self) -> None:
        """Nothing to reset."""

    def start_trial(self, trial: int) -> None:
        """Nothing per trial."""

    def end_trial(self, trial: int) -> None:
        """Nothing per trial."""

    def command(self, t, q, v, ref) -> ControlOutput:
        """The held effort, all of it 'feedback'."""
        zero = np.zeros(1)
        return ControlOutput(self.tau, self.tau, self.tau, zero, zero, zero)

    def update(self, t, q, v, ref, out) -> None:
        """No state."""


def track_main(argv: list[str], capsys) -> tuple[int, str, str]:
    """Run ``python -m app.track`` in-process: (exit status, stdout, stderr)."""
    from app import track as track_cli

    try:
        code = track_cli.main(argv)
    except SystemExit as exc:  # argparse errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


#: Sensor models the estimators' bit-for-bit tests run on: the OSL-class device, with three
#: ticks of delay, and with dropped samples, a spike and a stuck encoder.
SENSOR_CASES = {
    "osl": OSL,
    "delay-3": OSL.with_(delay_ticks=3),
    "faults": OSL.with_(
        drop_rate=0.1,
        spikes=(Spike(2, 0.100, 100.0),),
        stuck=(StuckEncoder(1, 0.200, 0.050),),
        seed=3,
    ),
}


def gait_ticks(robot: RobotModel, device, seed: int, count: int, stale: float = 0.08):
    """(measurement, command in force) per tick along the designed gait, through ``device``.

    The leg is 1 mrad off the reference (a slow sine); the commands are the reference's
    inverse dynamics plus noise (5 N or N m); a fraction ``stale`` of the ticks get no new
    sample (the last one again, so the next new one comes after a gap: a loop steps on its
    grid).

    Returns:
        (the ticks' (measurement, u_applied) pairs, the commands U (count, n)).
    """
    from robots.prosthesis.reference import blended_reference

    rng = np.random.default_rng(seed)
    t = np.arange(count) * device.period
    r, rd, rdd = blended_reference(strides=1).evaluate(t)
    sensor = device.device(robot)
    U = np.array([robot.rnea(a, b, c) for a, b, c in zip(r, rd, rdd, strict=True)])
    U += rng.normal(scale=5.0, size=U.shape)
    out, previous = [], None
    for k in range(count):
        m = sensor.sample(t[k], np.concatenate([r[k] + 1e-3 * np.sin(0.01 * k), rd[k]]))
        if previous is not None and rng.random() < stale:
            m = previous
        out.append((m, U[k - 1] if k else np.zeros(robot.n)))
        previous = m
    return out, U
