"""
Reproduce the paper: ILC trials of the nominal experiment
=========================================================

A short version of section 4.1 (``python -m robots.prosthesis.run`` runs the full one:
10 trials of four strides). The 3-joint test robot walks one 1.2 s stride on the treadmill
belt from the paper's x_initial under ILC + PD-SDRE + SMC with Table 2's tuning; the
iterative learning rule (27) updates the feedforward after every trial.
"""

# %%
# Run five trials
# ---------------
# The reference is the designed gait, joined to x_initial by a 0.2 s quintic blend.
import matplotlib.pyplot as plt
import numpy as np

from rbc import BlendedTrajectory
from robots.prosthesis.experiment import PAPER_TABLE3, nominal_experiment
from robots.prosthesis.parameters import X_INITIAL
from robots.prosthesis.reference import BLEND_TIME, default_reference

reference = BlendedTrajectory(
    default_reference(strides=1), X_INITIAL[:3], X_INITIAL[3:], BLEND_TIME
)
run = nominal_experiment(reference, duration=1.2, iterations=5, progress=False)

for trial in run.trials:
    m = trial.metrics
    print(
        f"trial {trial.index + 1}: RMSE1/0.02 m = {m.rmse1_normalized:.3g}, "
        f"RMSE2 = {m.rmse[1]:.3g} rad, RMSE3 = {m.rmse[2]:.3g} rad, "
        f"feedback RMSU = {', '.join(f'{u:.3g}' for u in m.rmsu_feedback)}"
    )

# %%
# Beside Table 3
# --------------
# Trial 1 has no learned feedforward yet: it is Table 3's "PD-SDRE + SMC" row. The paper's
# values are for its own (not public) gait data; ours start on the reference, so every error
# is far smaller — see :doc:`/paper` for why.
paper = PAPER_TABLE3["ILC + PD-SDRE + SMC"]
final = run.final.metrics
print("metric          ours (last trial)   paper")
print(f"RMSE1/0.02 m    {final.rmse1_normalized:<19.3g} {paper['rmse1_normalized']}")
print(f"RMSE2 [rad]     {final.rmse[1]:<19.3g} {paper['rmse2']}")
print(f"RMSE3 [rad]     {final.rmse[2]:<19.3g} {paper['rmse3']}")

# %%
# The learning curve
# ------------------
# Rule (27) drives the feedforward towards the model's inverse dynamics of the reference
# geometrically (by 1 − α = 0.3 per trial), so on the nominal plant the error falls by about
# that factor per trial until it reaches the 1 kHz sampling floor.
trials = np.arange(1, len(run.trials) + 1)
rmse = np.array([t.metrics.rmse for t in run.trials])  # (trials, 3) [m, rad, rad]
fig, ax = plt.subplots(figsize=(6, 3.5))
for j, label in enumerate(("hip [m]", "thigh [rad]", "knee [rad]")):
    ax.semilogy(trials, rmse[:, j], "o-", label=label)
ax.set_xlabel("ILC trial")
ax.set_ylabel("RMSE")
ax.set_xticks(trials)
ax.set_title("ILC + PD-SDRE + SMC, nominal leg, one stride")
ax.grid(True, which="both", alpha=0.3)
ax.legend()
fig.tight_layout()
plt.show()
