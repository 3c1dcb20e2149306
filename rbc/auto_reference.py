"""An automatic, feasible reference for any robot: a smooth motion around a held pose.

:func:`auto_reference` needs nothing but the robot model, so any URDF can be tried in one
line (``app.track --reference auto``):

1. **Hold pose** (:func:`hold_pose`): the middle of each joint's range (0 for a continuous
   joint). If gravity there needs more than :data:`HOLD_FRACTION` of an effort limit, the
   pose moves (``scipy.optimize.minimize``, L-BFGS-B within the limits shrunk by
   :data:`POSITION_MARGIN` of each range) to one that minimises Σ (G_i(q) / τ_max,i)⁸ (a
   smooth stand-in for the largest ratio) plus a small pull towards the middle.
2. **Motion**: r_j(t) = q*_j + A_j sin(h_j 2π t / T) with h_j = 1, 2, 1, 2, … (so joints
   do not all move in phase), a periodic :class:`~rbc.trajectory.FourierTrajectory` of one
   period T. A_j is at most :data:`AMPLITUDE` (0.25 rad or 0.02 m) and stays
   :data:`EDGE_MARGIN` of the range inside the limits.
3. **Feasibility**: the inverse dynamics of the reference (:func:`rbc.feasibility.
   feasibility_report`, friction included) must stay within :data:`EFFORT_FRACTION` of
   every effort limit (the rest is the feedback's headroom); otherwise all amplitudes are
   halved, up to :data:`HALVINGS` times.

A robot that no pose can hold within the fraction is refused with
:class:`~rbc.exceptions.InfeasibleReferenceError`, naming the worst joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from rbc.exceptions import InfeasibleReferenceError, ParameterError
from rbc.feasibility import FeasibilityReport, feasibility_report
from rbc.model import RobotModel
from rbc.trajectory import FourierTrajectory

#: Default reference length (one period) [s].
DURATION = 4.0

#: Gravity at the hold pose may use this fraction of each effort limit before the pose moves.
HOLD_FRACTION = 0.5

#: The whole reference may use this fraction of each effort limit [-].
EFFORT_FRACTION = 0.8

#: The hold pose stays this fraction of each joint's range inside its limits [-].
POSITION_MARGIN = 0.15

#: The motion stays this fraction of each joint's range inside its limits [-].
EDGE_MARGIN = 0.05

#: Largest amplitude A_j by joint kind: revolute and continuous [rad], prismatic [m].
AMPLITUDE = {"revolute": 0.25, "continuous": 0.25, "prismatic": 0.02}

#: How many times the amplitudes may be halved to meet :data:`EFFORT_FRACTION`.
HALVINGS = 6

#: Weight of the pull towards the middle of the range in the hold-pose objective [-].
CENTRE_WEIGHT = 1e-3


@dataclass(frozen=True, eq=False)
class AutoReference:
    """An automatic reference and why it is feasible.

    Attributes:
        trajectory: The reference, periodic with the given period, ``duration`` long.
        pose: The hold pose q*, shape (n,) [m or rad].
        amplitude: A_j, shape (n,) [m or rad] (after any halving).
        harmonic: h_j, shape (n,) [-].
        hold_fraction: |G_i(q*)| / τ_max,i, shape (n,) [-].
        scale: Factor applied to the first-choice amplitudes (1, 0.5, 0.25, ...).
        report: The feasibility report of ``trajectory``.
    """

    trajectory: FourierTrajectory
    pose: np.ndarray
    amplitude: np.ndarray
    harmonic: np.ndarray
    hold_fraction: np.ndarray
    scale: float
    report: FeasibilityReport


def _limits(robot: RobotModel) -> np.ndarray:
    """Effort limits with non-positive or infinite ones as inf (they bound nothing), (n,)."""
    tau = np.asarray(robot.effort_limit, dtype=float)
    return np.where(np.isfinite(tau) & (tau > 0.0), tau, np.inf)


def _box(robot: RobotModel, margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower and upper bounds shrunk by ``margin`` of the range, and the middle, each (n,)."""
    lower, upper = robot.lower.astype(float), robot.upper.astype(float)
    bounded = np.isfinite(lower) & np.isfinite(upper)
    lower, upper = np.where(bounded, lower, -np.pi), np.where(bounded, upper, np.pi)
    span = upper - lower
    return lower + margin * span, upper - margin * span, 0.5 * (lower + upper)


def hold_fraction(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """|G_i(q)| / τ_max,i, shape (n,) [-] (0 for a joint without a finite limit)."""
    return np.abs(robot.gravity(q)) / _limits(robot)


def hold_pose(robot: RobotModel, target: float = HOLD_FRACTION) -> np.ndarray:
    """A pose within the limits that gravity loads to at most ``target`` of each limit if it can.

    Args:
        robot: The robot.
        target: Largest acceptable |G_i| / τ_max,i at the middle of the ranges [-].

    Returns:
        The middle of the ranges if it meets ``target``, else the minimiser described in
        the module docstring, shape (n,) [m or rad].
    """
    lo, hi, middle = _box(robot, POSITION_MARGIN)
    if np.max(hold_fraction(robot, middle)) <= target:
        return middle
    scale = np.maximum(hi - lo, 1e-9)
    limits = _limits(robot)

    def cost(q: np.ndarray) -> float:
        ratio = robot.gravity(q) / limits
        return float(np.sum(ratio**8) + CENTRE_WEIGHT * np.sum(((q - middle) / scale) ** 2))

    best = middle
    # a few starts: the middle and the box's quarter points (gravity is not convex)
    starts = [middle, lo + 0.25 * (hi - lo), lo + 0.75 * (hi - lo)]
    for start in starts:
        result = minimize(cost, start, method="L-BFGS-B", bounds=list(zip(lo, hi, strict=True)))
        if np.max(hold_fraction(robot, result.x)) < np.max(hold_fraction(robot, best)):
            best = result.x
    return np.clip(best, lo, hi)


def auto_reference(
    robot: RobotModel, period: float = DURATION, duration: float | None = None
) -> AutoReference:
    """A smooth periodic reference around :func:`hold_pose`, within position and effort limits.

    Args:
        robot: The robot (its effort limits must be the ones the run will use).
        period: Period T of the reference [s], > 0.
        duration: Length of a run of it [s] (default one period); the feasibility check
            covers one period.

    Returns:
        The :class:`AutoReference`.

    Raises:
        ParameterError: On a non-positive period or duration.
        InfeasibleReferenceError: If gravity alone at the best pose needs more than
            :data:`EFFORT_FRACTION` of an effort limit, or no amplitude scale fits.
    """
    duration = period if duration is None else duration
    for name, value in (("period", period), ("duration", duration)):
        if not (np.isfinite(value) and value > 0.0):
            raise ParameterError(f"{name} must be a finite number > 0 s, got {value}")
    pose = hold_pose(robot)
    held = hold_fraction(robot, pose)
    worst = int(np.argmax(held))
    if held[worst] > EFFORT_FRACTION:
        raise InfeasibleReferenceError(
            f"{robot.path or 'robot'}: no pose within the position limits holds the robot "
            f"against gravity with {100 * EFFORT_FRACTION:.0f} % of its effort limits; the "
            f"best pose found needs {100 * held[worst]:.0f} % of joint "
            f"{robot.joint_names[worst]!r}'s limit ({robot.effort_limit[worst]:g}); raise "
            "the limit (effort_limit in a --tuning file) or give a reference CSV"
        )
    lower, upper = robot.lower.astype(float), robot.upper.astype(float)
    bounded = np.isfinite(lower) & np.isfinite(upper)
    room = np.full(robot.n, np.inf)  # (n,) [m or rad]; unbounded joints have room
    room[bounded] = (
        np.minimum(pose - lower, upper - pose)[bounded] - EDGE_MARGIN * (upper - lower)[bounded]
    )
    cap = np.array([AMPLITUDE[kind] for kind in robot.joint_types])
    first = np.clip(np.minimum(cap, room), 0.0, None)
    harmonic = 1.0 + (np.arange(robot.n) % 2)
    K = int(harmonic.max())
    scale, report, trajectory = 1.0, None, None
    for _ in range(HALVINGS + 1):
        amplitude = scale * first
        coefficients = np.zeros((robot.n, 2 * K + 1))
        coefficients[:, 0] = pose
        coefficients[np.arange(robot.n), K + harmonic.astype(int)] = amplitude  # b_{h_j}
        trajectory = FourierTrajectory(period, coefficients, robot.joint_names, duration)
        report = feasibility_report(
            robot, FourierTrajectory(period, coefficients, robot.joint_names, period)
        )
        if np.all(report.effort_peak <= EFFORT_FRACTION * _limits(robot)):
            return AutoReference(trajectory, pose, amplitude, harmonic, held, scale, report)
        scale *= 0.5
    used = report.effort_peak / _limits(robot)
    j = int(np.argmax(used))
    raise InfeasibleReferenceError(
        f"{robot.path or 'robot'}: even with amplitudes scaled by {2 * scale:g} the automatic "
        f"reference needs {100 * used[j]:.0f} % of joint {robot.joint_names[j]!r}'s effort "
        f"limit (at most {100 * EFFORT_FRACTION:.0f} %); give a reference CSV"
    )
