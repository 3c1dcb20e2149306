"""The SDRE family's command of one state in one compiled call, the gain held (deferred).

A real-time loop's deadline is the command: with the Riccati gain deferred
(:class:`~controllers.sdre.RiccatiController` ``defer_gain``) the command is the feedback
−(A e + B ė) with held gains, the sliding mode, the learned feedforward H(t), the
compensation u_add = G + R + T_e and the saturation (28) — a few dozen flops on vectors
of n. :func:`command_into` computes all of them in one call, each part by the operations
of the law's separate steps in their order (:func:`~controllers.sdre.linear_feedback_into`,
:func:`~controllers.sliding_mode.sliding_term_into`, the ILC's linear interpolation,
:func:`rbc.dynamics.friction_force_into`, :class:`~controllers.compensation.ModelCompensation`
and :func:`rbc.control.assemble`): the same numbers, bit for bit. What it cannot compute —
G(q) and the contact's Jᵀf (Pinocchio), tanh(q̇) (numpy's, which is not the C library's) —
its caller hands it.

The constant operands travel in one array, the *plan* (:func:`command_plan`): the gains A
and B, the sliding mode's Γ, Φ, −K_d, the friction coefficients f, b and the effort limits.
"""

from __future__ import annotations

import numba
import numpy as np

from controllers.sliding_mode import SlidingMode, sliding_term_into
from rbc.dynamics import friction_force_into
from rbc.jit import F8, IN_MATRIX, IN_VECTOR, MATRIX, VECTOR, jit
from rbc.model import RobotModel

#: Rows of a plan after the gains (2n rows): Γ, Φ, −K_d, f, b, the effort limits.
PLAN_ROWS = ("gamma", "phi", "neg_k_d", "friction", "damping", "limit")

#: :func:`command_into`'s flag: the law has a sliding mode (rows Γ, Φ, −K_d are used).
WITH_SLIDING_MODE = 1

_IN_C_MATRIX = numba.types.Array(numba.float64, 2, "C", readonly=True)


def command_plan(
    A: np.ndarray,
    B: np.ndarray,
    sliding_mode: SlidingMode | None,
    robot: RobotModel,
    limit: np.ndarray,
) -> np.ndarray:
    """The constant operands of :func:`command_into` in one array, shape (2n + 6, n).

    Args:
        A: Gain on e, shape (n, n) (K_SP, or K_p).
        B: Gain on ė, shape (n, n) (K_SD, or K_d).
        sliding_mode: The law's sliding mode, or None (its rows are then zero, unused).
        robot: The controller's model (its friction f and damping b, shape (n,)).
        limit: Effort limits, shape (n,) [N or N m].

    Returns:
        Rows: A, B, then :data:`PLAN_ROWS`.
    """
    n = A.shape[0]
    plan = np.zeros((2 * n + len(PLAN_ROWS), n))
    plan[:n], plan[n : 2 * n] = A, B
    if sliding_mode is not None:
        plan[2 * n : 2 * n + 3] = sliding_mode.gamma, sliding_mode.phi, sliding_mode.neg_k_d
    plan[2 * n + 3 :] = robot.friction, robot.damping, limit
    return plan


@jit(numba.void(VECTOR, VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR))
def tracking_errors_into(e, e_dot, q, v, r, rd):  # pragma: no cover - compiled
    """The tracking errors e = q − r and ė = q̇ − ṙ, each (n,), into ``e`` and ``e_dot``."""
    for i in range(q.shape[0]):
        e[i] = q[i] - r[i]
        e_dot[i] = v[i] - rd[i]


@jit(
    numba.void(
        MATRIX, IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR, _IN_C_MATRIX, numba.intp,
        IN_MATRIX, numba.intp, F8, IN_VECTOR, IN_VECTOR, IN_VECTOR,
    )
)  # fmt: skip
def command_into(out, q, v, r, rd, plan, flags, H, k, w, g, tanh_v, jtf):  # pragma: no cover
    """One state's command and its parts, into ``out`` (6, n): the rows of ControlOutput.

    Rows: u (saturated), the unsaturated sum, feedback −(A e + B ė), the sliding mode's
    term (zero without one), the learned feedforward, u_add = (G + R) + (−Jᵀf). The
    saturation is :func:`rbc.control.saturate`'s for limits > 0 (a NaN stays NaN); with a
    limit ≤ 0 the caller saturates row 1 itself (numpy's signed zeros).

    Args:
        out: Output, (6, n) [N or N m].
        q: Positions, (n,) [m or rad].
        v: Velocities, (n,) [m/s or rad/s].
        r: Reference positions, (n,).
        rd: Reference velocities, (n,).
        plan: :func:`command_plan`, (2n + 6, n).
        flags: :data:`WITH_SLIDING_MODE`, or 0.
        H: The learned feedforward's grid, (N, n) — (0, n) for none; row k and k + 1
            interpolated with weight w (row 0 for k < 0, the last row for k ≥ N − 1).
        k: The grid row at or before the time.
        w: The weight of row k + 1.
        g: G(q), (n,).
        tanh_v: numpy's tanh(q̇), (n,).
        jtf: The contact's generalized force Jᵀf, (n,).
    """
    n = q.shape[0]
    e = np.empty(n)
    e_dot = np.empty(n)
    tracking_errors_into(e, e_dot, q, v, r, rd)
    a = np.dot(plan[:n], e)
    b = np.dot(plan[n : 2 * n], e_dot)
    if flags & WITH_SLIDING_MODE:
        sliding_term_into(out[3], e, e_dot, plan[2 * n], plan[2 * n + 1], plan[2 * n + 2])
    else:
        out[3, :] = 0.0
    friction = np.empty(n)
    friction_force_into(friction, tanh_v, v, plan[2 * n + 3], plan[2 * n + 4])
    limit = plan[2 * n + 5]
    rows = H.shape[0]
    share = 1.0 - w
    for i in range(n):
        feedback = -(a[i] + b[i])
        if rows == 0:
            learned = 0.0
        elif k < 0:
            learned = H[0, i]
        elif k >= rows - 1:
            learned = H[rows - 1, i]
        else:
            learned = share * H[k, i] + w * H[k + 1, i]
        compensation = (g[i] + friction[i]) + (-jtf[i])
        total = feedback + out[3, i]
        total += learned
        total += compensation
        u = total
        if u < -limit[i]:
            u = -limit[i]
        if u > limit[i]:
            u = limit[i]
        out[0, i] = u
        out[1, i] = total
        out[2, i] = feedback
        out[4, i] = learned
        out[5, i] = compensation
