"""The controllers of Table 3 and the reference laws, built with the leg's tuning.

Every controller is built by name from :data:`REGISTRY` (:func:`build`, :func:`entry`);
an unknown name raises :class:`rbc.exceptions.ChoiceError` listing the valid ones.

Gains the papers state are used as stated: Table 2's Q, R, α, K_d, Γ, Φ for the
PD-SDRE family, the integral SDRE's (e, ė) weight and SMC, and the LQR. Gains they leave
unstated (the integral weight of Bavarsad et al. 2020 for this leg; all gains of the
adaptive impedance law of Azimi et al. 2015 for this leg; the PD, computed-torque
reference laws) are tuned by :func:`tune`, a deterministic search on a short nominal
run minimising :func:`tuning_cost`, and stored below as constants. Reproduce them with::

    python -c "from robots.prosthesis.comparison import tune; print(tune())"

Procedure (:func:`tune`): the nominal URDF plant, the blended default reference and
x_initial, 1 kHz sampled control, one trial of :data:`TUNING_DURATION` s. For a bandwidth
ω [rad/s] (PD, computed torque, adaptive impedance): (1) ω shared by the three joints,
over :data:`BANDWIDTH_GRID`; (2) one coordinate pass: joint by joint (hip, thigh, knee),
every grid value for that joint with the others held, keeping the best. The integral
weight ratio ρ (Q_σ = ρ · Q_pos) is a 1-D search over :data:`INTEGRAL_GRID`. The
adaptive law's boundary layer φ, adaptation dead zone δ and rate γ are a 3-D grid
(:data:`PHI_GRID` × :data:`DEADZONE_GRID` × :data:`GAMMA_GRID`, :func:`tune_adaptation`)
minimising J(nominal plant) + J(plant with all P +30 %) (on the nominal plant alone the
initial estimate is exact and adaptation has nothing to learn).
The standard-form laws (LQR, integral SDRE) scale Table 2's Q by κ over
:data:`Q_SCALE_GRID`, then the integral's ρ.
Ties keep the earlier grid value.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from controllers.adaptive_impedance import AdaptiveImpedance
from controllers.base import Controller
from controllers.computed_torque import ComputedTorque, critically_damped
from controllers.integral_sdre import IntegralSdre
from controllers.lqr import FixedLqr
from controllers.pd_gravity import PdGravity
from controllers.sliding_mode import SlidingMode
from rbc.exceptions import ChoiceError, NonFiniteError, RbcError
from rbc.model import RobotModel
from rbc.simulation import Plant, RigidBodyPlant
from robots.experiment import LearningRun, run_trials
from robots.prosthesis.experiment import (
    CONTROL_PERIOD,
    TABLE2,
    Tuning,
    belt,
    build_controller,
    leg_model,
)
from robots.prosthesis.parameters import HIP_NORMALISATION, P_NAMES, X_INITIAL
from robots.prosthesis.reference import blended_reference

# ----------------------------------------------------------------- tuned constants
# Produced by tune() (see the module docstring); re-run it after changing the model,
# the reference, the cost or the grids, and paste its output here. Values at the edge of
# a grid (640 rad/s, ρ = 1e5) are where J stopped falling or the next value failed
# (PD/adaptive at 640 rad/s on thigh/knee: J ≈ 6–8, sampled-loop chatter and saturation).
# The adaptive law (tune_adaptation, 112 candidates): with the dead zone tied to φ = 2 the
# sliding variable never leaves it and every γ ties (J = 0.0262: no adaptation); with a
# separate dead zone δ = 1e-4 and γ = 100 J falls to 0.0039 (γ = 1000 gives 1.28, the
# estimate overshoots; δ = 1e-3: 0.0047); φ ≤ 0.5 saturates or chatters.

#: PD + gravity: ω per joint [rad/s]; K_p = m_ii ω², K_d = 2 m_ii ω, m_ii = M(x_initial)_ii.
PD_BANDWIDTH = (640.0, 320.0, 320.0)
#: Computed torque: ω per joint [rad/s]; K_p = ω², K_d = 2ω.
CT_BANDWIDTH = (640.0, 640.0, 640.0)
#: Adaptive impedance: ω per joint [rad/s]; λ = ω/2, B_t = 2 m_ii ω (K_t = m_ii ω²).
AI_BANDWIDTH = (640.0, 320.0, 320.0)
#: Adaptive impedance: adaptation rate γ (Γ = γ diag(max(|θ₀|, floor)²)).
AI_GAMMA = 100.0
#: Adaptive impedance: boundary layer φ of the robust term [m/s, rad/s, rad/s]; k of the
#: robust term is Table 2's K_d.
AI_PHI = 2.0
#: Adaptive impedance: dead zone δ of the adaptation [m/s, rad/s] (None: δ = φ).
AI_DEADZONE: float | None = 1e-4
#: Integral SDRE: Q_σ = ρ · diag(Q_pos) [1/s²].
INTEGRAL_RATIO = 1e5
#: Integral SDRE: Q_I = κ · blockdiag(ρ Q_pos, Q_Table2) (R = Table 2's).
INTEGRAL_SCALE = 0.01
#: Fixed-gain LQR: Q = κ · Q_Table2 (R = Table 2's).
LQR_SCALE = 0.01

#: Projection box of the adaptive law: θ₀ ± (50 % |θ₀| + 1e-3), wider than ±30 %.
AI_BOUND = 0.5

# -------------------------------------------------------------- tuning procedure
#: Length of the tuning run [s]: the 0.2 s blend and most of one 1.2 s stride.
TUNING_DURATION = 1.2
#: Bandwidths tried [rad/s] (1 kHz sampling: ωT ≤ 0.64).
BANDWIDTH_GRID = (10.0, 20.0, 40.0, 80.0, 160.0, 320.0, 640.0)
#: Integral weight ratios ρ tried [1/s²].
INTEGRAL_GRID = (1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6)
#: Scales κ of Table 2's Q tried for the standard-form laws (LQR, integral SDRE). With
#: κ = 1 their knee loop is ≈ (Q_q3 / (R m_33²))^(1/4) ≈ 1.8 krad/s, too fast for 1 kHz.
Q_SCALE_GRID = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)
#: Adaptation rates γ tried.
GAMMA_GRID = (0.0, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)
#: Boundary layers φ of the adaptive law tried [m/s, rad/s] (robust term and dead zone).
PHI_GRID = (2.0, 0.5, 0.1, 0.02)
#: Adaptation dead zone δ [m/s or rad/s] (None: δ = φ, adaptation stops inside the
#: robust term's boundary layer, as in Slotine and Li).
DEADZONE_GRID = (None, 1e-2, 1e-3, 1e-4)
#: Scales of the tracking terms of the cost [m, rad, rad].
ERROR_SCALE = (0.02, 0.01, 0.01)
#: Weight of the effort term of the cost.
EFFORT_WEIGHT = 0.1
#: Weight of the saturation term of the cost.
SATURATION_WEIGHT = 10.0


def _diag_mass(robot: RobotModel) -> np.ndarray:
    """m_ii of M(x_initial), shape (3,) [kg, kg m², kg m²]."""
    return np.diag(robot.mass_matrix(X_INITIAL[:3])).copy()


def _smc(robot: RobotModel, tuning: Tuning) -> SlidingMode:
    return SlidingMode(robot.n, tuning.gamma, tuning.k_d, tuning.phi)


@dataclass(frozen=True)
class Gains:
    """The unstated gains, as tuned (defaults: the constants above).

    Attributes:
        pd_bandwidth: PD + gravity ω per joint [rad/s].
        ct_bandwidth: Computed torque ω per joint [rad/s].
        ai_bandwidth: Adaptive impedance ω per joint [rad/s].
        ai_gamma: Adaptation rate γ.
        ai_phi: Boundary layer φ of the adaptive law's robust term [m/s or rad/s].
        ai_deadzone: Dead zone δ of its adaptation [m/s or rad/s] (None: δ = φ).
        integral_ratio: ρ of Q_σ = ρ Q_pos [1/s²].
        integral_scale: κ of the integral SDRE's weight.
        lqr_scale: κ of the LQR's weight.
    """

    pd_bandwidth: tuple[float, ...] = PD_BANDWIDTH
    ct_bandwidth: tuple[float, ...] = CT_BANDWIDTH
    ai_bandwidth: tuple[float, ...] = AI_BANDWIDTH
    ai_gamma: float = AI_GAMMA
    ai_phi: float = AI_PHI
    ai_deadzone: float | None = AI_DEADZONE
    integral_ratio: float = INTEGRAL_RATIO
    integral_scale: float = INTEGRAL_SCALE
    lqr_scale: float = LQR_SCALE


GAINS = Gains()

Builder = Callable[[RobotModel, object, float, Gains], Controller]


def _ilc(robot, reference, duration, gains):
    return build_controller(robot, reference, duration, TABLE2, learning=True)


def _pd_sdre(robot, reference, duration, gains):
    return build_controller(robot, reference, duration, TABLE2, learning=False)


def _integral(robot, reference, duration, gains):
    n = robot.n
    Q = gains.integral_scale * np.asarray(TABLE2.Q)
    return IntegralSdre(
        robot,
        gains.integral_ratio * Q[:n],
        Q,
        np.asarray(TABLE2.R),
        contact=belt(robot),
        sliding_mode=_smc(robot, TABLE2),
    )


def _adaptive(robot, reference, duration, gains):
    w = np.asarray(gains.ai_bandwidth)
    return AdaptiveImpedance(
        robot,
        bandwidth=0.5 * w,
        damping=2.0 * _diag_mass(robot) * w,
        k_robust=TABLE2.k_d,
        phi=gains.ai_phi,
        gamma=gains.ai_gamma,
        deadzone=gains.ai_deadzone,
        bound=AI_BOUND,
        contact=belt(robot),
    )


def _pd(robot, reference, duration, gains):
    w = np.asarray(gains.pd_bandwidth)
    m = _diag_mass(robot)
    return PdGravity(robot, m * w**2, 2.0 * m * w, contact=belt(robot))


def _ct(robot, reference, duration, gains):
    kp, kd = critically_damped(gains.ct_bandwidth, robot.n)
    return ComputedTorque(robot, kp, kd, contact=belt(robot))


def _lqr(robot, reference, duration, gains):
    return FixedLqr(
        robot,
        gains.lqr_scale * np.asarray(TABLE2.Q),
        np.asarray(TABLE2.R),
        X_INITIAL[:3],
        contact=belt(robot),
    )


@dataclass(frozen=True)
class Entry:
    """One controller of the comparison.

    Attributes:
        name: Registry key (command-line name).
        label: Display name (the paper's column title where it has one).
        paper: Key of the paper's Table 3 column in ``PAPER_TABLE3``, or ``None``.
        learns: Runs several ILC trials (the others run one).
        gains: Where the gains come from.
        builder: (robot, reference, duration, gains) → controller.
    """

    name: str
    label: str
    paper: str | None
    learns: bool
    gains: str
    builder: Builder


REGISTRY: dict[str, Entry] = {
    e.name: e
    for e in (
        Entry(
            "ilc-pd-sdre-smc", "ILC + PD-SDRE + SMC", "ILC + PD-SDRE + SMC", True, "Table 2", _ilc
        ),
        Entry("pd-sdre-smc", "PD-SDRE + SMC", "PD-SDRE + SMC", False, "Table 2", _pd_sdre),
        Entry(
            "integral-sdre-smc",
            "Integral State Control + SDRE + SMC",
            "Integral State Control + SDRE + SMC",
            False,
            "Table 2 R, SMC; Q = kappa (rho Q_pos, Q_Table2), kappa, rho tuned",
            _integral,
        ),
        Entry(
            "adaptive-impedance",
            "Robust Adaptive Impedance Control",
            "Robust Adaptive Impedance Control",
            False,
            "omega, gamma, phi tuned; k = Table 2 K_d",
            _adaptive,
        ),
        Entry("pd-gravity", "PD + gravity compensation", None, False, "omega tuned", _pd),
        Entry("computed-torque", "Computed torque (RNEA) + PD", None, False, "omega tuned", _ct),
        Entry(
            "lqr",
            "Fixed-gain LQR (at x_initial)",
            None,
            False,
            "Table 2 R; Q = kappa Q_Table2, kappa tuned",
            _lqr,
        ),
    )
}

#: Registry keys in table order.
NAMES = tuple(REGISTRY)


def entry(name: str) -> Entry:
    """The registry entry called ``name``; raises ChoiceError listing the valid names."""
    if name not in REGISTRY:
        raise ChoiceError("controller", name, NAMES)
    return REGISTRY[name]


def display_label(name: str, gains: Gains = GAINS) -> str:
    """The row label of ``name`` as printed, saying when adaptation is off.

    The registry label, plus "(γ = 0: adaptation off)" when the adaptive law runs with
    ``gains.ai_gamma == 0`` (robust impedance control with the nominal model's
    feedforward Y θ₀). The paper mapping (``Entry.paper``) is unchanged.
    """
    e = entry(name)
    if name == "adaptive-impedance" and gains.ai_gamma == 0.0:
        return f"{e.label} (γ = 0: adaptation off)"
    return e.label


def parse_names(text: str) -> list[str]:
    """A comma-separated list of controller names, each checked (ChoiceError)."""
    names = [s.strip() for s in text.split(",") if s.strip()]
    for name in names:
        entry(name)
    return names


def build(
    name: str, robot: RobotModel, reference, duration: float, gains: Gains = GAINS
) -> Controller:
    """Build the controller ``name`` on the controller's model ``robot``."""
    return entry(name).builder(robot, reference, duration, gains)


def run_controller(
    name: str,
    reference,
    duration: float,
    iterations: int = TABLE2.iterations,
    *,
    plant: Plant | None = None,
    gains: Gains = GAINS,
    progress: bool = False,
    x0: np.ndarray = X_INITIAL,
    control_period: float | None = CONTROL_PERIOD,
    **simulate_kwargs,
) -> LearningRun:
    """Run one controller on the leg from ``x0`` (learning ones ``iterations`` trials).

    Args:
        name: Registry key.
        reference: Trajectory to track.
        duration: Trial length [s].
        iterations: Trials of a learning controller (the others run one).
        plant: The simulated leg; default the nominal URDF leg on the belt.
        gains: The tuned gains.
        progress: Progress bar on stderr.
        x0: Initial state (6,).
        control_period: Controller period [s].
        **simulate_kwargs: Passed to the simulator.
    """
    e = entry(name)
    robot = leg_model()
    controller = e.builder(robot, reference, duration, gains)
    if plant is None:
        plant_robot = leg_model()
        plant = RigidBodyPlant(plant_robot, belt(plant_robot))
    return run_trials(
        plant,
        controller,
        reference,
        x0,
        duration,
        iterations if e.learns else 1,
        normalisation=HIP_NORMALISATION,
        progress=progress,
        joint_names=robot.joint_names,
        control_period=control_period,
        **simulate_kwargs,
    )


# ---------------------------------------------------------------------- tuning
def tuning_cost(metrics) -> float:
    """J = Σ RMSE_i / e_i + 0.1 Σ RMSU_fb,j / limit_j + 10 max_j saturated fraction.

    Args:
        metrics: :class:`rbc.metrics.TrackingMetrics` of one run.

    Returns:
        J [dimensionless]; e = :data:`ERROR_SCALE`, limits (1200 N, 900 N m, 400 N m),
        RMSU_fb the feedback + robust part.
    """
    limits = np.array([1200.0, 900.0, 400.0])
    tracking = float(np.sum(np.asarray(metrics.rmse) / np.asarray(ERROR_SCALE)))
    effort = float(np.sum(np.asarray(metrics.rmsu_feedback) / limits))
    return tracking + EFFORT_WEIGHT * effort + SATURATION_WEIGHT * max(metrics.saturation_fraction)


def _cost(name: str, gains: Gains, plant: Plant | None = None) -> float:
    reference = blended_reference(strides=1)
    try:
        run = run_controller(name, reference, TUNING_DURATION, 1, plant=plant, gains=gains)
    except (NonFiniteError, RbcError):
        return float("inf")
    return tuning_cost(run.final.metrics)


def _search_bandwidth(name: str, field: str, base: Gains, log) -> tuple[float, ...]:
    best_w, best_j = None, np.inf
    for w in BANDWIDTH_GRID:
        j = _cost(name, replace(base, **{field: (w, w, w)}))
        log(f"{name} {field}={w} J={j:.5g}")
        if j < best_j:
            best_w, best_j = (w, w, w), j
    for joint in range(3):
        for w in BANDWIDTH_GRID:
            trial = list(best_w)
            trial[joint] = w
            if tuple(trial) == best_w:
                continue
            j = _cost(name, replace(base, **{field: tuple(trial)}))
            log(f"{name} {field}={tuple(trial)} J={j:.5g}")
            if j < best_j:
                best_w, best_j = tuple(trial), j
    return best_w


def _search_scalar(name: str, field: str, grid, base: Gains, log, plant=None) -> float:
    best_v, best_j = grid[0], np.inf
    for value in grid:
        j = _cost(name, replace(base, **{field: value}), plant)
        log(f"{name} {field}={value} J={j:.5g}")
        if j < best_j:
            best_v, best_j = value, j
    return best_v


def tune_adaptation(g: Gains, log: Callable[[str], None] = print) -> Gains:
    """The adaptive law's (φ, δ, γ) grid on the nominal and the all-P +30 % plants.

    Minimises J(nominal) + J(+30 %) over :data:`PHI_GRID` × :data:`DEADZONE_GRID` ×
    :data:`GAMMA_GRID` with the bandwidth of ``g``; ties keep the earlier grid value.
    """
    from robots.prosthesis.plant import PerturbedLegPlant

    heavy = PerturbedLegPlant.scaled({name: 1.3 for name in P_NAMES})
    best = (np.inf, g)
    for phi in PHI_GRID:
        for deadzone in DEADZONE_GRID:
            for gamma in GAMMA_GRID:
                trial = replace(g, ai_phi=phi, ai_deadzone=deadzone, ai_gamma=gamma)
                j = _cost("adaptive-impedance", trial)  # inf when a run fails
                j += _cost("adaptive-impedance", trial, heavy)
                log(
                    f"adaptive-impedance phi={phi} deadzone={deadzone} gamma={gamma} "
                    f"J(nominal) + J(+30 %)={j:.5g}"
                )
                if j < best[0]:
                    best = (j, trial)
    return best[1]


def tune(log: Callable[[str], None] = print) -> Gains:
    """Run the documented search (module docstring) and return the chosen gains.

    Deterministic: the same model, reference and grids give the same result. Takes
    a few minutes on one core. Order: PD ω; computed-torque ω; adaptive ω (γ = 0,
    φ = 2, Table 2's Φ); adaptive (φ, γ) on nominal + (+30 %) plants; LQR κ; integral κ (ρ = 1);
    integral ρ. The starting values are fixed, not the stored constants.
    """
    g = replace(GAINS, ai_gamma=0.0, ai_phi=2.0, integral_ratio=1.0)
    g = replace(g, pd_bandwidth=_search_bandwidth("pd-gravity", "pd_bandwidth", g, log))
    g = replace(g, ct_bandwidth=_search_bandwidth("computed-torque", "ct_bandwidth", g, log))
    g = replace(g, ai_bandwidth=_search_bandwidth("adaptive-impedance", "ai_bandwidth", g, log))
    g = tune_adaptation(g, log)
    g = replace(g, lqr_scale=_search_scalar("lqr", "lqr_scale", Q_SCALE_GRID, g, log))
    g = replace(
        g,
        integral_scale=_search_scalar("integral-sdre-smc", "integral_scale", Q_SCALE_GRID, g, log),
    )
    return replace(
        g,
        integral_ratio=_search_scalar("integral-sdre-smc", "integral_ratio", INTEGRAL_GRID, g, log),
    )
