"""
Learning while walking
======================

Rule (27) learns the model (its feedforward tends to the reference's inverse dynamics,
whatever the errors were) and restarts every trial from x_initial. The error-driven ILC of
:mod:`controllers.error_ilc` learns from the errors the leg actually makes, stride after
stride, while it walks on: heel strikes from the controller's belt model, a feedforward
memory over one stride's phase, and a gain chosen by a convergence condition on the loop's
own linearisation. Here the plant is 30 % heavier in every parameter of equation (2) than
the controller's model — ``python -m robots.prosthesis.walking --strides 20 --perturb
all=1.3`` runs the full comparison.
"""

# %%
# Walk five strides with each learning law
# ----------------------------------------
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import robots
from robots.prosthesis.walking import leg_walk

heavier = {f"P{i}": 1.3 for i in range(1, 9)}
strides = 5
runs = {
    "error-driven ILC": leg_walk("error", strides, perturbation=heavier),
    "rule (27) per stride": leg_walk("paper", strides, perturbation=heavier),
}
for label, walk in runs.items():
    rmse = np.array([m.rmse for m in walk.strides])  # (strides, 3)
    print(f"{label}: stride 1 → {strides}, thigh RMSE {rmse[0, 1]:.3g} → {rmse[-1, 1]:.3g} rad")
design = runs["error-driven ILC"].design
print(f"design: Q-filter {design.q_cutoff:g} Hz, γ = {design.gain:g}, ρ = {design.factor:.3f}")

# %%
# RMSE per stride
# ---------------
fig, axes = plt.subplots(1, 3, figsize=(9, 3.2), sharex=True)
k = np.arange(1, strides + 1)
for label, walk in runs.items():
    rmse = np.array([m.rmse for m in walk.strides])
    for j, ax in enumerate(axes):
        ax.semilogy(k, rmse[:, j], "o-", label=label)
for ax, name in zip(axes, ("hip [m]", "thigh [rad]", "knee [rad]"), strict=True):
    ax.set_title(f"RMSE, {name}")
    ax.set_xlabel("stride")
    ax.set_xticks(k)
    ax.grid(True, which="both", alpha=0.3)
axes[0].legend(fontsize=8)
fig.tight_layout()
plt.show()

# %%
# The human gait on the OSL-class device
# --------------------------------------
# The shipped human stride lasts 1.2333 s — no whole number of 1 ms ticks: every stride
# is resampled onto the same 1233 phases, and its metrics are taken over its own span.
# ``examples/walking_on_device.py`` walks it on the OSL-class device (14-bit encoders, one
# tick of delay, 50 Hz actuators) with the EKF and device-aware gains, 20 strides per law,
# on the nominal leg and with all P +30 % (≈ 1 h of runs); its per-stride RMSE is committed
# as JSON, plotted here.
figures = Path(robots.__file__).resolve().parents[1] / "docs" / "figures"  # the project's
runs = json.loads((figures / "walking_device_human.json").read_text())
fig, axes = plt.subplots(2, 3, figsize=(9, 5.4), sharex=True)
for row, (title, key) in zip(axes, (("nominal", "nom"), ("all P +30 %", "p13")), strict=True):
    for law, label in (("err", "error-driven ILC"), ("paper", "rule (27) per stride")):
        run = runs[f"dev_{law}_{key}"]
        rmse = np.array(run["rmse"])
        rmse[:, 0] = run["rmse1_normalized"]
        k = np.arange(1, rmse.shape[0] + 1)
        for j, ax in enumerate(row):
            ax.semilogy(k, rmse[:, j], "o-" if law == "err" else "s--", ms=3, label=label)
    for ax, name in zip(row, ("RMSE1 / 0.02 m", "RMSE2 [rad]", "RMSE3 [rad]"), strict=True):
        ax.set_title(f"{name}, {title}", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
for ax in axes[-1]:
    ax.set_xlabel("stride")
axes[0, 0].legend(fontsize=8)
fig.tight_layout()
plt.show()
