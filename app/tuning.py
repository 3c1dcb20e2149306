"""Default tuning of ILC + PD-SDRE + SMC derived from a robot, and TOML overrides.

The rule (:func:`default_tuning`) needs only what a URDF gives: the mass matrix at the
reference's first sample q₀, the effort limits τ_max and the joint types, plus the
controller period T. Per joint i:

1. Effective inertia m_i = 1 / (M⁻¹)_ii(q₀) [kg or kg m²]: the inertia joint i shows when
   the other joints are free (≤ M_ii; the coupled modes then stay nearer their targets).
   The loop's inertia is m̃_i = max(m_i, T (b_i + f_i)) for a sampled controller: a joint
   whose velocity settles within one period (m_i / (b_i + f_i) < T, damping b and friction
   slope f from the URDF) responds to a held feedback effort Δu by Δq̇ = Δu / (b_i + f_i)
   per period, once u_add cancels R(q̇) at the last sample — an inertia (b_i + f_i) T. The
   allegro hand's fingers (m ≈ 1e-6–1e-5 kg m², b + f ≈ 8–22 N m s) get m̃ ≈ 0.01–0.02;
   every other shipped robot keeps m̃ = m.
2. Full-effort error e_i = 0.01 m (prismatic) or 0.02 rad (revolute): the tracking error at
   which the proportional term alone would use the whole effort limit.
3. Target natural frequency ω_i = clip(√(τ_max,i / (m_i e_i)), ω_min, ω_max) [rad/s], with
   ω_max = 0.2 / T (200 rad/s at 1 kHz: ω T ≤ 0.2 keeps a zero-order-hold loop close to its
   continuous design) and ω_min = 5 rad/s. A joint without a finite limit gets ω_max.
4. Stiffness k_i = m̃_i ω_i², damping c_i = 2 ζ m̃_i ω_i with ζ = 1 (critical) (m̃ in
   steps 3–8; step 7 subtracts the true m_i, which the CARE sees).
5. R = ρ I with ρ = 1 / τ̄², τ̄ the largest finite effort limit (Bryson's rule on the
   input). R is uniform on purpose: with R = ρ I the (1, 1) block of the CARE gives
   K12 M⁻¹ R⁻¹ M⁻¹ K12ᵀ = Q_pos, so the PD-SDRE gain (17) is *exactly*
   K_SP = Q_pos / √(ρ max Q_pos) for every state and every M; per-joint R would mix the
   joints through the ‖·‖₂ of (17)–(18).
6. Q_pos,i = ρ k_max k_i, which makes K_SP = diag(k) exactly.
7. Q_vel,i = ρ (c_max c_i − 2 m_i √(k_max k_i)), floored at 1 % of ρ c_max c_i. The (2, 2)
   block of the CARE is K22 M⁻¹R⁻¹M⁻¹K22 = Q_vel + K12 + K12ᵀ + O(C) with K12 ≈ √(ρ Q_pos) M,
   so for a diagonal M and C = 0 this gives K_SD = diag(c) exactly. With a coupled M,
   K12's diagonal is √(ρ q_i) M_ii ≥ √(ρ q_i) m_i and K_SD comes out −15 % … +30 % of c, which
   keeps the coupled modes' damping ratios ≥ 0.7 (subtracting M_ii instead would match
   K_SD's diagonal but let modal damping drop to ≈ 0.56 on the double pendulum). When the
   floor binds (LQR cannot give ζ < 1/√2 on the stiffest joint) the joint is more damped.
8. Sliding mode: Γ_i = ω_i / 4 [1/s]; K_d,i = 0.05 τ_max,i (5 % of the limit; 0.05 k_i e_i
   without a finite limit); φ_i = Γ_i e_sat,i with e_sat,i = τ_max,i / k_i the error that
   saturates the P term. Inside the boundary layer the SMC then adds 5 % of k_i to the
   stiffness and 0.2 m_i ω_i (0.1 c_i) to the damping: robustness, not a second controller.
9. ILC learning rate α = 0.7 (Table 2).

For the leg at the paper's x_initial this gives ω ≈ (49, 136, 200) rad/s against Table 2's
(440, 174, 581) rad/s: softer, because Table 2's hip gain uses the 1200 N limit at a 0.12 mm
error. Overrides (:func:`load_overrides`) replace any final value or the rule's inputs.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import asdict, dataclass, replace
from typing import NamedTuple

import numpy as np

from app.trials import CONTROL_PERIOD
from rbc.exceptions import ParameterError
from rbc.model import RobotModel, joint_kinds

#: Full-effort error e_i by joint kind: prismatic [m], revolute [rad].
FULL_EFFORT_ERROR = {"prismatic": 0.01, "revolute": 0.02}

#: ω_max T: the largest target natural frequency times the controller period [-].
BANDWIDTH_PERIOD_PRODUCT = 0.2

#: Smallest target natural frequency [rad/s].
OMEGA_MIN = 5.0

#: Default damping ratio ζ [-].
ZETA = 1.0

#: Γ_i = ω_i / GAMMA_DIVISOR.
GAMMA_DIVISOR = 4.0

#: K_d,i as a fraction of the effort limit [-].
SMC_EFFORT_FRACTION = 0.05

#: Floor of Q_vel,i as a fraction of ρ c_max c_i [-].
Q_VEL_FLOOR = 0.01

#: ILC learning rate α (Table 2).
ALPHA = 0.7

#: Per-joint keys of a tuning file (each n values, or one value for all joints).
JOINT_KEYS = ("R", "gamma", "k_d", "phi", "omega")

#: Keys of a tuning file: final values (Q: 2n values), the rule's inputs (omega, zeta) and
#: the robot's effort limits (effort_limit: n values, one, or a table joint = value).
VALID_KEYS = ("Q", "R", "alpha", "effort_limit", "gamma", "k_d", "omega", "phi", "zeta")


@dataclass(frozen=True)
class Tuning:
    """Parameters of ILC + PD-SDRE + SMC for an n-joint robot (the one tuning type).

    Made by the rule (:func:`default_tuning`, which also records its targets ``omega``,
    ``zeta`` and ``inertia``) or stated, as Table 2 for the leg
    (:data:`robots.prosthesis.gains.TABLE2`, targets ``None``).

    Attributes:
        Q: Diagonal of the state weight (positions then velocities), length 2n.
        R: Diagonal of the input weight, length n.
        gamma: Diagonal of Γ [1/s], length n.
        k_d: Diagonal of K_d [N or N m], length n.
        phi: Boundary-layer widths φ_i [m/s or rad/s], length n.
        alpha: ILC learning rate α, 0 < α < 1.
        omega: Target natural frequencies ω_i the rule used [rad/s], length n, or None.
        zeta: Target damping ratio ζ the rule used [-], or None.
        inertia: Effective inertias m_i = 1 / (M⁻¹)_ii(q₀) [kg or kg m²], length n, or None.
    """

    Q: tuple[float, ...]
    R: tuple[float, ...]
    gamma: tuple[float, ...]
    k_d: tuple[float, ...]
    phi: tuple[float, ...]
    alpha: float
    omega: tuple[float, ...] | None = None
    zeta: float | None = None
    inertia: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        n = len(self.R)
        for name in ("gamma", "k_d", "phi", "omega", "inertia"):
            value = getattr(self, name)
            if value is not None and len(value) != n:
                raise ParameterError(
                    f"tuning {name} has {len(value)} entries, expected {n} (one per joint)"
                )
        if len(self.Q) != 2 * n:
            raise ParameterError(
                f"tuning Q has {len(self.Q)} entries, expected {2 * n} (positions then velocities)"
            )
        for name in ("Q", "R", "gamma", "k_d", "phi"):
            values = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(values)) or np.any(values <= 0.0):
                raise ParameterError(f"tuning {name} must be finite and > 0, got {values.tolist()}")
        if not 0.0 < self.alpha < 1.0:
            raise ParameterError(f"tuning alpha must be in (0, 1), got {self.alpha}")

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.R)

    def as_dict(self) -> dict:
        """The tuning as a JSON-ready dict (lists for the diagonals; targets if set)."""
        return {
            k: list(v) if isinstance(v, tuple) else v
            for k, v in asdict(self).items()
            if v is not None
        }


def _per_joint(name: str, value, n: int) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).astype(float)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ParameterError(f"{name} must be finite and > 0, got {arr.tolist()}")
    return arr


def default_tuning(
    robot: RobotModel,
    q0: np.ndarray,
    *,
    control_period: float | None = CONTROL_PERIOD,
    omega=None,
    zeta: float = ZETA,
) -> Tuning:
    """The documented rule of this module's docstring, evaluated for ``robot``.

    Args:
        robot: The controller's model.
        q0: Configuration where the inertia is read (the reference's first sample),
            shape (n,) [m or rad].
        control_period: Controller period T [s] setting ω_max = 0.2 / T; ``None`` (controller
            inside the integrator) uses ω_max = 200 rad/s.
        omega: Target natural frequencies [rad/s], scalar or shape (n,), instead of rule
            step 3 (the effort-based choice).
        zeta: Target damping ratio ζ [-], > 0.

    Returns:
        The :class:`Tuning`.

    Raises:
        ParameterError: On a non-positive period, ω or ζ, or a robot without a moving joint.
        MasslessJointError: If M(q₀) is not positive definite (a joint moving no inertia).
    """
    n = robot.n
    if n == 0:
        raise ParameterError(f"{robot.path or 'robot'}: no moving joint, nothing to tune")
    robot.check_mass_matrix(q0)
    if control_period is not None and not control_period > 0.0:
        raise ParameterError(f"control period must be > 0 s, got {control_period}")
    if not (math.isfinite(zeta) and zeta > 0.0):
        raise ParameterError(f"zeta must be finite and > 0, got {zeta}")
    period = CONTROL_PERIOD if control_period is None else control_period
    omega_max = BANDWIDTH_PERIOD_PRODUCT / period
    m_model = 1.0 / np.diag(np.linalg.inv(robot.mass_matrix(q0)))  # (n,) [kg or kg m²]
    m = m_model
    if control_period is not None:  # a damping-dominated joint's inertia seen by the loop
        m = np.maximum(m_model, period * np.diag(robot.friction_derivative(np.zeros(n))))
    e = np.array([FULL_EFFORT_ERROR[k] for k in joint_kinds(robot)])  # (n,) [m or rad]
    tau = robot.effort_limit.astype(float)
    limited = np.isfinite(tau) & (tau > 0.0)
    if omega is None:
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(limited, np.sqrt(np.where(limited, tau, 1.0) / (m * e)), omega_max)
        w = np.clip(w, OMEGA_MIN, max(omega_max, OMEGA_MIN))
    else:
        w = _per_joint("omega", omega, n)
    k = m * w**2  # (n,) [N/m or N m/rad]
    c = 2.0 * zeta * m * w  # (n,) [N s/m or N m s/rad]
    tau_bar = float(tau[limited].max()) if np.any(limited) else 1.0
    rho = 1.0 / tau_bar**2
    q_pos = rho * k.max() * k
    q_vel_exact = rho * (c.max() * c - 2.0 * m_model * np.sqrt(k.max() * k))
    q_vel = np.maximum(q_vel_exact, Q_VEL_FLOOR * rho * c.max() * c)
    gamma = w / GAMMA_DIVISOR
    e_sat = np.where(limited, np.where(limited, tau, 0.0) / k, e)
    k_d = SMC_EFFORT_FRACTION * k * e_sat
    phi = gamma * e_sat
    return Tuning(
        Q=tuple(np.concatenate([q_pos, q_vel]).tolist()),
        R=(rho,) * n,
        gamma=tuple(gamma.tolist()),
        k_d=tuple(k_d.tolist()),
        phi=tuple(phi.tolist()),
        alpha=ALPHA,
        omega=tuple(w.tolist()),
        zeta=float(zeta),
        inertia=tuple(m.tolist()),
    )


class ClosedLoopModes(NamedTuple):
    """Modes of the PD-SDRE loop linearised at one state (SMC and ILC left out).

    Attributes:
        frequency: Natural frequencies |λ| of [[0, I], [−M⁻¹K_SP, −M⁻¹K_SD]], ascending,
            shape (2n,) [rad/s] (each mode appears with its conjugate).
        damping: Damping ratios −Re λ / |λ|, same order, shape (2n,) [-].
        K_SP: Proportional gain at the state, shape (n, n).
        K_SD: Derivative gain at the state, shape (n, n).
    """

    frequency: np.ndarray
    damping: np.ndarray
    K_SP: np.ndarray
    K_SD: np.ndarray


def closed_loop_modes(
    robot: RobotModel, tuning: Tuning, q: np.ndarray, v: np.ndarray | None = None
) -> ClosedLoopModes:
    """The PD-SDRE gains of ``tuning`` at (q, v) and the modes they give M ë + K_SD ė + K_SP e.

    Args:
        robot: The controller's model.
        tuning: The tuning to check.
        q: Positions, shape (n,).
        v: Velocities, shape (n,) (default zero).
    """
    from controllers.pd_sdre import pd_gains
    from controllers.sdre import RiccatiGain

    v = np.zeros(robot.n) if v is None else v
    terms = robot.terms(q, v)
    M_inv = np.linalg.inv(terms.M)
    gain = RiccatiGain(robot.n, np.asarray(tuning.Q), np.asarray(tuning.R))
    K_SP, K_SD = pd_gains(gain.solve(M_inv, terms.C), M_inv, gain.R_inv)
    n = robot.n
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -M_inv @ K_SP
    A[n:, n:] = -M_inv @ K_SD
    lam = np.linalg.eigvals(A)
    order = np.argsort(np.abs(lam))
    lam = lam[order]
    return ClosedLoopModes(np.abs(lam), -lam.real / np.abs(lam), K_SP, K_SD)


def _vector(path: str, key: str, value, length: int, scalar_ok: bool) -> tuple[float, ...]:
    if isinstance(value, bool):
        raise ParameterError(f"{path}: {key} must be numbers, got {value!r}")
    if isinstance(value, int | float):
        if not scalar_ok:
            raise ParameterError(f"{path}: {key} must be a list of {length} numbers, got {value!r}")
        return (float(value),) * length
    if not isinstance(value, list) or not all(
        isinstance(x, int | float) and not isinstance(x, bool) for x in value
    ):
        raise ParameterError(f"{path}: {key} must be a list of numbers, got {value!r}")
    if len(value) != length:
        raise ParameterError(f"{path}: {key} has {len(value)} entries, expected {length}")
    return tuple(float(x) for x in value)


def _effort_limits(path: str, value, joint_names: list[str] | None, n: int) -> tuple:
    """``effort_limit`` of a tuning file: one number, n numbers, or a table joint = number.

    Returns a tuple of n entries, ``None`` where a table leaves the URDF's value.
    """
    if isinstance(value, dict):
        if joint_names is None:
            raise ParameterError(f"{path}: effort_limit as a table needs the joint names")
        unknown = sorted(set(value) - set(joint_names))
        if unknown:
            raise ParameterError(
                f"{path}: effort_limit names unknown joint(s) {unknown}; joints are {joint_names}"
            )
        out = []
        for name in joint_names:
            x = value.get(name)
            if x is not None and (isinstance(x, bool) or not isinstance(x, int | float)):
                raise ParameterError(f"{path}: effort_limit.{name} must be a number, got {x!r}")
            out.append(None if x is None else float(x))
        values = tuple(out)
    else:
        values = _vector(path, "effort_limit", value, n, scalar_ok=True)
    for name, x in zip(joint_names or range(n), values, strict=True):
        if x is not None and not (math.isfinite(x) and x > 0.0):
            raise ParameterError(f"{path}: effort_limit of joint {name!r} must be > 0, got {x}")
    return values


def effort_limit_override(path: str | os.PathLike | None, robot: RobotModel) -> np.ndarray | None:
    """The effort limits [N or N m], shape (n,), with a tuning file's ``effort_limit`` applied.

    Joints the file does not name keep the URDF's value. ``None`` when there is no file or
    the file has no ``effort_limit`` key.

    Raises:
        ParameterError: See :func:`load_overrides`.
    """
    if path is None:
        return None
    given = load_overrides(path, robot.n, robot.joint_names).get("effort_limit")
    if given is None:
        return None
    return np.array([u if x is None else x for u, x in zip(robot.effort_limit, given, strict=True)])


def load_overrides(path: str | os.PathLike, n: int, joint_names: list[str] | None = None) -> dict:
    """Read a tuning TOML file and check its keys and lengths.

    The file holds top-level keys from :data:`VALID_KEYS`: ``Q`` (2n numbers: positions then
    velocities), ``R``, ``gamma``, ``k_d``, ``phi`` (n numbers or one for all joints),
    ``alpha``, the rule's inputs ``omega`` (n numbers or one) [rad/s] and ``zeta``, and the
    robot's ``effort_limit`` [N or N m] (n numbers, one, or a table ``joint = value`` for
    some joints; replaces the URDF's ``<limit effort>``, e.g. where it is missing or 0).

    Args:
        path: The TOML file.
        n: Number of joints of the robot.
        joint_names: The robot's joints (needed for ``effort_limit`` as a table).

    Returns:
        Key → value (tuples for vectors, floats for scalars).

    Raises:
        ParameterError: On a missing file, a TOML syntax error, an unknown key (the message
            lists the valid keys), a wrong length or a non-numeric value.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"tuning file not found: {path!r}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML: {exc}") from exc
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read tuning file: {exc.strerror}") from exc
    unknown = sorted(set(data) - set(VALID_KEYS))
    if unknown:
        raise ParameterError(
            f"{path}: unknown tuning key(s) {unknown}; valid keys are {list(VALID_KEYS)}"
        )
    out: dict = {}
    for key, value in data.items():
        if key == "Q":
            out[key] = _vector(path, key, value, 2 * n, scalar_ok=False)
        elif key == "effort_limit":
            out[key] = _effort_limits(path, value, joint_names, n)
        elif key in JOINT_KEYS:
            out[key] = _vector(path, key, value, n, scalar_ok=True)
        else:  # alpha, zeta
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(f"{path}: {key} must be a number, got {value!r}")
            out[key] = float(value)
    return out


def resolve_tuning(
    robot: RobotModel,
    q0: np.ndarray,
    *,
    control_period: float | None = CONTROL_PERIOD,
    path: str | os.PathLike | None = None,
) -> Tuning:
    """The default rule with the overrides of a TOML file (if any) applied.

    ``omega`` and ``zeta`` from the file feed the rule; the other keys replace its outputs.

    Args:
        robot: The controller's model.
        q0: Configuration of the rule's inertia, shape (n,).
        control_period: Controller period [s] (see :func:`default_tuning`).
        path: Tuning TOML file, or ``None`` for the rule alone.
    """
    overrides = {} if path is None else load_overrides(path, robot.n, robot.joint_names)
    overrides.pop("effort_limit", None)  # the robot's, applied by effort_limit_override
    tuning = default_tuning(
        robot,
        q0,
        control_period=control_period,
        omega=overrides.pop("omega", None),
        zeta=overrides.pop("zeta", ZETA),
    )
    try:
        return replace(tuning, **overrides)
    except ParameterError as exc:
        raise ParameterError(f"{os.fspath(path)}: {exc}") from exc
