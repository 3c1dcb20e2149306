"""The leg's tuned values: Table 2's tuning and the stored gains of the comparison laws.

Gains the papers state are used as stated: Table 2's Q, R, α, K_d, Γ, Φ for the PD-SDRE
family, the integral SDRE's (e, ė) weight and SMC, and the LQR. Gains they leave unstated
(the integral weight of Bavarsad et al. 2020 for this leg; all gains of the adaptive
impedance law of Azimi et al. 2015 for this leg; the PD and computed-torque reference
laws) are tuned by :func:`robots.prosthesis.tune.tune` and stored below as constants.
Reproduce them with::

    python -c "from robots.prosthesis.tune import tune; print(tune())"
"""

from __future__ import annotations

from app.registry import ComparisonGains
from app.tuning import Tuning

#: Table 2 of the paper: Q (q1, q2, q3, q̇1, q̇2, q̇3), R, Γ [1/s], K_d [N, N m, N m],
#: Φ [m/s, rad/s, rad/s] and the ILC learning rate α.
TABLE2 = Tuning(
    Q=(1e13, 1e11, 1e11, 1e6, 1e5, 5e5),
    R=(0.1, 0.1, 0.1),
    gamma=(51.0, 27.0, 9.0),
    k_d=(50.0, 75.0, 40.0),
    phi=(2.0, 2.0, 2.0),
    alpha=0.7,
)

#: Table 2's number of ILC trials.
TABLE2_ITERATIONS = 10

# ----------------------------------------------------------------- tuned constants
# Produced by tune() (see robots/prosthesis/tune.py); re-run it after changing the model,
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

#: The leg's comparison gains, as tuned.
GAINS = ComparisonGains(  # the fields in order: the constants above
    PD_BANDWIDTH, CT_BANDWIDTH, AI_BANDWIDTH, AI_GAMMA, AI_PHI, AI_DEADZONE,
    INTEGRAL_RATIO, INTEGRAL_SCALE, LQR_SCALE,
)  # fmt: skip

#: Where each Table 3 controller's gains come from (printed and written by ``table3``).
GAINS_SOURCE = {
    "ilc-pd-sdre-smc": "Table 2",
    "pd-sdre-smc": "Table 2",
    "integral-sdre-smc": "Table 2 R, SMC; Q = kappa (rho Q_pos, Q_Table2), kappa, rho tuned",
    "adaptive-impedance": "omega, gamma, phi tuned; k = Table 2 K_d",
    "pd-gravity": "omega tuned",
    "computed-torque": "omega tuned",
    "lqr": "Table 2 R; Q = kappa Q_Table2, kappa tuned",
}
