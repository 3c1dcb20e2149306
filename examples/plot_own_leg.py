"""
Your own leg with Table 2's values
==================================

The leg's definition (:data:`robots.prosthesis.definition.LEG`: Table 2's gains, the
treadmill belt, the paper's x_initial and gaits) takes another description of the same three
joints. :func:`robots.prosthesis.urdf_gen.urdf_text` writes that description from Table 1's
values (:class:`robots.prosthesis.parameters.ProsthesisParameters`); change the ones you
know for your leg, and both the simulated plant and the controller's model are your leg,
under Table 2's tuning. What ``RobotSpec(urdf=...)`` changes is the body — masses, lengths,
centres of mass, inertias, the hip slide's friction ``f`` and the thigh's damping ``b``;
the belt (``S_z``, ``k_b``, ``beta``) and the gait stay Table 1's and the paper's, so keep
the lengths close to Table 1's or the foot no longer meets the belt as the gait expects.
"""

# %%
# Table 1, as the generator takes it
# ----------------------------------
# SI units: masses [kg], lengths [m], inertias about the centre of mass [kg m²], ``f`` [N],
# ``b`` [N m s], ``k_b`` [N/m].
import dataclasses
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

from app import ExperimentSpec, LearningSpec, ReferenceSpec, RobotSpec, run
from robots.prosthesis.definition import LEG
from robots.prosthesis.parameters import NOMINAL
from robots.prosthesis.urdf_gen import urdf_text

for field in dataclasses.fields(NOMINAL):
    print(f"{field.name:>4} = {getattr(NOMINAL, field.name):g}")

# %%
# Your leg: a lighter thigh and a heavier shank
# ---------------------------------------------
# A 7 kg thigh and a 3 kg shank (Table 1: 8.57 kg and 2.29 kg), their inertias scaled with
# the masses. The file is a URDF like ``urdf/prosthesis.urdf``; a file whose joints are not
# the leg's (``hip_vertical``, ``thigh``, ``knee``) is refused in one line.
mine = dataclasses.replace(
    NOMINAL,
    m2=7.0,
    I2z=NOMINAL.I2z * 7.0 / NOMINAL.m2,
    m3=3.0,
    I3z=NOMINAL.I3z * 3.0 / NOMINAL.m3,
)
path = Path(tempfile.mkdtemp()) / "my_leg.urdf"
path.write_text(urdf_text(mine))

spec = ExperimentSpec(
    robot=RobotSpec(definition=LEG, urdf=path),  # plant and controller model: your leg
    reference=ReferenceSpec(strides=1),  # one stride of the designed gait, from x_initial
    learning=LearningSpec(iterations=3),  # ILC + PD-SDRE + SMC, Table 2's tuning
)
result = run(spec)
for trial in result.run.trials:
    m = trial.metrics
    print(
        f"trial {trial.index + 1}: RMSE hip {m.rmse[0] * 1e3:.4f} mm, thigh "
        f"{m.rmse[1] * 1e3:.4f} mrad, knee {m.rmse[2] * 1e3:.4f} mrad, "
        f"RMSE1/0.02 m = {m.rmse1_normalized:.3g}"
    )

# %%
# Tracking, first and last trial
# ------------------------------
# The first 0.2 s blend the reference from x_initial into the gait (heel strike at t = 0,
# stance about 60 % of the stride). Trial 1 has no learned feedforward yet; by trial 3
# rule (27) has supplied most of the inertial feedforward.
first, last = result.run.trials[0].result, result.run.final.result
scale = (1e3, 1e3, 1e3)  # mm, mrad, mrad
fig, axes = plt.subplots(3, 2, figsize=(9, 5.5), sharex=True)
for j, (name, unit) in enumerate((("hip", "m"), ("thigh", "rad"), ("knee", "rad"))):
    axes[j, 0].plot(last.t, last.r[:, j], "k--", lw=1, label="reference")
    axes[j, 0].plot(last.t, last.q[:, j], "C0", lw=1, label="trial 3")
    axes[j, 0].set_ylabel(f"{name} [{unit}]")
    for trial, result_k in ((1, first), (len(result.run.trials), last)):
        error = (result_k.q[:, j] - result_k.r[:, j]) * scale[j]
        axes[j, 1].plot(result_k.t, error, lw=0.8, label=f"trial {trial}")
    axes[j, 1].set_ylabel(f"error [m{unit}]")
axes[0, 0].legend(loc="upper right", fontsize=8)
axes[0, 1].legend(loc="upper right", fontsize=8)
axes[-1, 0].set_xlabel("t [s]")
axes[-1, 1].set_xlabel("t [s]")
fig.suptitle("Your leg (thigh 7 kg, shank 3 kg) under Table 2's tuning")
fig.tight_layout()
plt.show()
