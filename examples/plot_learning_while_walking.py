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
import matplotlib.pyplot as plt
import numpy as np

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
