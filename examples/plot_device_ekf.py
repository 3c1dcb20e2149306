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
# Device, estimator, gains, law
# -----------------------------
import matplotlib.pyplot as plt
import numpy as np

from app.device_tuning import added_delay, device_tuning
from app.registry import build_controller
from app.trials import run_trials
from estimators import make_estimator
from rbc import BlendedTrajectory, RigidBodyPlant
from rbc.device import OSL
from robots.prosthesis.experiment import belt, leg_model, leg_setup
from robots.prosthesis.parameters import HIP_NORMALISATION, X_INITIAL
from robots.prosthesis.reference import BLEND_TIME, default_reference

robot = leg_model()  # the controller's and the estimator's model
reference = BlendedTrajectory(
    default_reference(strides=1), X_INITIAL[:3], X_INITIAL[3:], BLEND_TIME
)
duration = reference.base.duration  # [s]
device = OSL.with_(seed=1)
estimator = make_estimator("ekf", robot, device, belt(robot))
tuning = device_tuning(robot, reference(0.0)[0], device, added_delay=added_delay(estimator))
print("device-aware natural frequencies ω [rad/s]:", np.round(tuning.omega, 1))
law = build_controller("ilc-pd-sdre-smc", leg_setup(robot, reference, duration, tuning=tuning))

# %%
# Two trials through the device
# -----------------------------
plant_robot = leg_model()
plant = RigidBodyPlant(plant_robot, belt(plant_robot))
run = run_trials(
    plant,
    law,
    reference,
    X_INITIAL,
    duration,
    2,
    normalisation=HIP_NORMALISATION,
    progress=False,
    control_period=device.period,
    device=device.device(plant_robot),
    estimator=estimator,
)
final = run.final.result
m = run.final.metrics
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
