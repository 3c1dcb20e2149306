"""
Your URDF robot from Python
===========================

The controllers are robot-agnostic: any fixed-base URDF with revolute, continuous,
prismatic, fixed and mimic joints runs under the same stack. :func:`app.track.track`
loads the robot, reads a reference CSV (column ``t`` [s] and one column per joint), derives
the gains from the robot with the default tuning rule (:func:`app.tuning.default_tuning`)
and runs ILC trials — what ``python -m app.track --urdf PATH --reference CSV`` does.
Here: the shipped two-joint double pendulum.
"""

# %%
# The tuning rule, evaluated for this robot
# -----------------------------------------
import matplotlib.pyplot as plt
import numpy as np

import urdf
from app.track import track
from app.tuning import default_tuning
from rbc import RobotModel, load_csv
from robots.shipped import ROBOTS_DIRECTORY

urdf_path = urdf.path("double_pendulum")
csv = ROBOTS_DIRECTORY / "double_pendulum" / "data" / "reference.csv"
robot = RobotModel.from_urdf(urdf_path)
reference = load_csv(csv, robot.joint_names)
tuning = default_tuning(robot, reference(0.0)[0])
print("joints:", robot.joint_names)
print("natural frequencies ω [rad/s]:", np.round(tuning.omega, 1))
print("K_d:", np.round(tuning.k_d, 2), " α:", tuning.alpha)

# %%
# Three ILC trials
# ----------------
result = track(urdf_path, csv, iterations=3)
for trial in result.run.trials:
    print(f"trial {trial.index + 1}: RMSE [rad] =", np.round(trial.metrics.rmse, 7))

# %%
# Reference and motion, first and last trial
# ------------------------------------------
fig, axes = plt.subplots(robot.n, 1, figsize=(6, 4.5), sharex=True)
first, last = result.run.trials[0].result, result.run.final.result
for j, ax in enumerate(axes):
    ax.plot(last.t, last.r[:, j], "k--", lw=1, label="reference")
    ax.plot(first.t, first.q[:, j], lw=1, label="trial 1")
    ax.plot(last.t, last.q[:, j], lw=1, label=f"trial {len(result.run.trials)}")
    ax.set_ylabel(f"{robot.joint_names[j]} [rad]")
axes[0].legend(loc="upper right", fontsize=8)
axes[-1].set_xlabel("t [s]")
fig.tight_layout()
plt.show()
