"""The tuner of the leg's comparison gains (stored in :mod:`robots.prosthesis.gains`).

:func:`tune` is a deterministic search on a short nominal run minimising
:func:`tuning_cost`; paste its result into :mod:`robots.prosthesis.gains`. Reproduce the
stored values with::

    python -c "from robots.prosthesis.tune import tune; print(tune())"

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
from dataclasses import replace

import numpy as np

from app.registry import ComparisonGains
from rbc.exceptions import NonFiniteError, RbcError
from robots.prosthesis.experiment import run_controller
from robots.prosthesis.gains import GAINS
from robots.prosthesis.parameters import P_NAMES
from robots.prosthesis.reference import blended_reference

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


def _cost(name: str, gains: ComparisonGains, perturbation: dict | None = None) -> float:
    reference = blended_reference(strides=1)
    try:
        run = run_controller(
            name, reference, TUNING_DURATION, 1, perturbation=perturbation, gains=gains
        )
    except (NonFiniteError, RbcError):
        return float("inf")
    return tuning_cost(run.final.metrics)


def _search_bandwidth(name: str, field: str, base: ComparisonGains, log) -> tuple[float, ...]:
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


def _search_scalar(name: str, field: str, grid, base: ComparisonGains, log) -> float:
    best_v, best_j = grid[0], np.inf
    for value in grid:
        j = _cost(name, replace(base, **{field: value}))
        log(f"{name} {field}={value} J={j:.5g}")
        if j < best_j:
            best_v, best_j = value, j
    return best_v


def tune_adaptation(g: ComparisonGains, log: Callable[[str], None] = print) -> ComparisonGains:
    """The adaptive law's (φ, δ, γ) grid on the nominal and the all-P +30 % plants.

    Minimises J(nominal) + J(+30 %) over :data:`PHI_GRID` × :data:`DEADZONE_GRID` ×
    :data:`GAMMA_GRID` with the bandwidth of ``g``; ties keep the earlier grid value.
    """
    heavy = {name: 1.3 for name in P_NAMES}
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


def tune(log: Callable[[str], None] = print) -> ComparisonGains:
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
