"""
Your URDF from the command line
===============================

Any fixed-base URDF with revolute, continuous, prismatic, fixed and mimic joints runs under
the paper's final law (ILC + PD-SDRE + SMC) with one command, no code. Here the robot is
``examples/three_link.urdf``, a three-link arm hanging under gravity (three revolute joints
about y, effort limits 30, 15 and 5 N m) — put your own file in its place. With
``--reference auto`` the command builds a feasible reference from the robot alone (a sine
about a pose it can hold); ``--reference my.csv`` reads yours (column ``t`` [s] and one
column per joint, named as in the URDF). The gains come from the default tuning rule
(:func:`app.tuning.default_tuning`), and ``--out DIR`` writes the final trial as
``metrics.json`` and ``timeseries.csv``.
"""

# %%
# The command
# -----------
# This script runs it in a subprocess from the project root, exactly as you would type it:
#
# .. code-block:: console
#
#     $ python -m app.track --urdf examples/three_link.urdf --reference auto \
#           --duration 2 --iterations 3 --out three_link_run --quiet
#
# It prints the reference's feasibility (peak effort per joint against its limit), one line
# per ILC trial and the final trial's table.
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import rbc

ROOT = Path(rbc.__file__).resolve().parents[1]  # the project root (the gallery runs elsewhere)
out = Path(tempfile.mkdtemp()) / "three_link_run"
command = [
    sys.executable,
    "-m",
    "app.track",
    "--urdf",
    "examples/three_link.urdf",
    "--reference",
    "auto",
    "--duration",
    "2",
    "--iterations",
    "3",
    "--out",
    str(out),
    "--quiet",
]
done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False)
print(done.stdout)
if done.returncode != 0:
    raise SystemExit(done.stderr)

# %%
# What it wrote
# -------------
# ``metrics.json`` holds the final trial's metrics with the joint names, the tuning the rule
# chose and the reference's feasibility; ``timeseries.csv`` one row per millisecond (``t``,
# then ``q_``, ``v_``, ``r_``, ``u_`` … per joint).
metrics = json.loads((out / "metrics.json").read_text())
print("joints:", metrics["joint_names"])
print("RMSE, last trial [rad]:", np.round(metrics["rmse"], 7))
print("natural frequencies ω [rad/s]:", np.round(metrics["tuning"]["omega"], 1))

# %%
# Reference and motion, last trial
# --------------------------------
series = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
names = metrics["joint_names"]
fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6, 4.5), sharex=True)
for j, name in enumerate(names):
    ax1.plot(series["t"], series[f"r_{name}"], "k--", lw=0.8)
    ax1.plot(series["t"], series[f"q_{name}"], f"C{j}", lw=1.2, label=name)
    ax2.plot(series["t"], (series[f"q_{name}"] - series[f"r_{name}"]) * 1e3, f"C{j}", lw=0.8)
ax1.set_ylabel("q [rad] (reference dashed)")
ax1.legend(loc="upper right", fontsize=8)
ax2.set_ylabel("q − r [mrad]")
ax2.set_xlabel("t [s]")
fig.suptitle("python -m app.track --urdf examples/three_link.urdf --reference auto")
fig.tight_layout()
plt.show()
