"""
The leg on an OSL-class device, with the EKF
============================================

The paper's law assumes the exact state, instantly. A real leg reads 14-bit encoders
(5 µm steps on the hip slide) one tick late and drives actuators with a 50 Hz torque
bandwidth (:data:`rbc.device.OSL`). Table 2's stiff gains have no phase margin through such
a device; the device-aware gains (:func:`app.device_tuning.device_tuning`) keep 45° of it,
and an extended Kalman filter (:class:`estimators.ekf.RigidBodyEkf`) turns the readings back
into a state. ``python -m robots.prosthesis.device_table`` runs every estimator and gain
set; this script first runs the table's headline with one trial per row, then one row in
full: EKF, device-aware gains, nominal leg, two ILC trials of one stride.
"""

# %%
# The headline: Table 2's gains against device-aware gains
# --------------------------------------------------------
# One trial of one stride (1.2 s) per row of ``device_table`` — the perfect state, the
# filtered difference and the EKF, each with Table 2's gains and with the device-aware ones
# (the SDRE filter's rows are the EKF's; see :doc:`/device`). A run whose joints leave their
# limits by half the range stops there: a divergence.
import re

import matplotlib.pyplot as plt
import numpy as np

import app
from robots.prosthesis.definition import LEG
from robots.prosthesis.device_table import ESTIMATOR_LABELS, Case, run_case

estimators = ("ideal", "difference", "ekf")
rows = {
    (e, g): run_case(Case(e, g, iterations=1)) for g in ("table2", "device") for e in estimators
}
for (e, g), row in rows.items():
    outcome = (
        f"RMSE1/0.02 m = {row['rmse1_normalized']:.3f}, knee {row['rmse'][2] * 1e3:.2f} mrad"
        if row["completed"]
        else row["reason"]
    )
    print(f"{ESTIMATOR_LABELS[e]:>20}, {g:>6} gains: {outcome}")

# %%
# How long each row walks, and how well
# -------------------------------------
# Left: the time each run lasted out of the 1.2 s stride. Right: the knee's RMSE of the
# runs that completed (trial 1: no learned feedforward yet).
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
y = np.arange(len(estimators))
for offset, gains, color in ((0.2, "table2", "C3"), (-0.2, "device", "C0")):
    lasted = []
    for e in estimators:
        row = rows[(e, gains)]
        stop = re.search(r"t = ([0-9.]+) s", row["reason"])  # "simulation diverged at t = …"
        lasted.append(1.2 if row["completed"] else float(stop.group(1)) if stop else 0.0)
    label = "Table 2's gains" if gains == "table2" else "device-aware gains"
    ax1.barh(y + offset, lasted, height=0.38, color=color, label=label)
ax1.set_yticks(y, [ESTIMATOR_LABELS[e] for e in estimators])
ax1.set_xlabel("time walked before diverging [s]")
ax1.axvline(1.2, color="k", ls=":", lw=1)  # the end of the stride
ax1.set_xlim(0, 1.25)
ax1.legend(loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=2, fontsize=8)
knee = [rows[(e, "device")]["rmse"][2] * 1e3 for e in estimators]
ax2.barh(y, knee, height=0.5, color="C0")
ax2.set_yticks(y, [ESTIMATOR_LABELS[e] for e in estimators])
ax2.set_xlabel("knee RMSE, device-aware gains [mrad]")
fig.suptitle("OSL-class device, one trial of one stride")
fig.tight_layout()
plt.show()

# %%
# The experiment as a specification
# ---------------------------------
# The same fields as ``python -m robots.prosthesis.run --strides 1 --device osl --estimator
# ekf --gains device --iterations 2``.
spec = app.ExperimentSpec(
    robot=app.RobotSpec(definition=LEG),  # Table 1's leg on the belt, from x_initial
    reference=app.ReferenceSpec(strides=1),
    controller=app.ControllerSpec(gains="device"),  # device-aware gains (default: Table 2)
    device=app.DeviceSpec(model="osl", seed=1),  # encoders, one tick of delay, 50 Hz actuators
    estimator=app.EstimatorSpec(name="ekf"),
    learning=app.LearningSpec(iterations=2),
)
result = app.run(spec)
print("device-aware natural frequencies ω [rad/s]:", np.round(result.tuning.omega, 1))

# %%
# Two trials through the device
# -----------------------------
final = result.final_result
m = result.final_metrics
print(
    f"RMSE hip {m.rmse[0] * 1e3:.3f} mm, thigh {m.rmse[1] * 1e3:.3f} mrad, "
    f"knee {m.rmse[2] * 1e3:.3f} mrad; RMSE1/0.02 m = {m.rmse1_normalized:.4f}"
)
print("time saturated:", [f"{s:.1%}" for s in m.saturation_fraction])
err_v = np.sqrt(np.mean((final.estimate_v - final.v) ** 2, axis=0))
print("EKF velocity RMS error [m/s, rad/s, rad/s]:", np.round(err_v, 4))

# %%
# Estimate against truth
# ----------------------
# The knee's velocity as the EKF estimates it from quantised, delayed positions, against the
# plant's true velocity, and the estimation error.
fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6, 4.5), sharex=True)
ax1.plot(final.t, final.v[:, 2], "k", lw=1.2, label="true")
ax1.plot(final.t, final.estimate_v[:, 2], "C1", lw=0.8, label="EKF estimate")
ax1.set_ylabel("knee velocity [rad/s]")
ax1.legend(loc="upper right")
ax2.plot(final.t, final.estimate_v[:, 2] - final.v[:, 2], "C3", lw=0.8)
ax2.set_ylabel("error [rad/s]")
ax2.set_xlabel("t [s]")
fig.suptitle("OSL-class device, EKF, device-aware gains (last trial)")
fig.tight_layout()
plt.show()
