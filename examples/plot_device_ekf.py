"""
The leg on an OSL-class device, with the EKF
============================================

The paper's law assumes the exact state, instantly. A real leg reads 14-bit encoders
(5 µm steps on the hip slide) one tick late and drives actuators with a 50 Hz torque
bandwidth (:data:`rbc.device.OSL`). Table 2's stiff gains have no phase margin through such
a device; the device-aware gains (:func:`app.device_tuning.device_tuning`) keep 45° of it,
and an extended Kalman filter (:class:`estimators.ekf.RigidBodyEkf`) turns the readings back
into a state. ``python -m robots.prosthesis.device_table`` runs every estimator and gain
set; this script runs one row: EKF, device-aware gains, nominal leg, two ILC trials of one
stride.
"""

# %%
# The experiment as a specification
# ---------------------------------
# The same fields as ``python -m robots.prosthesis.run --strides 1 --device osl --estimator
# ekf --gains device --iterations 2``.
import matplotlib.pyplot as plt
import numpy as np

import app
from robots.prosthesis.definition import LEG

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
