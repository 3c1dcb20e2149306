"""
The runs behind the docs: learning while walking on the human gait, on the device
=================================================================================

Not a gallery example (it takes ≈ 1 h on one core): it walks the shipped human gait
(``--reference human``, 1.2333 s strides, 1233 phase bins) on the OSL-class device with
the EKF and device-aware gains, with each learning law, on the nominal leg and with all
P +30 %, 20 strides each, and 30 strides of error-driven learning with stride times
varying ±3 % (the fixed sequence of :func:`robots.prosthesis.reference.stride_times`) on
ideal sensing (beside 30 constant strides; with the contact clock and with the phase
clock) and on the device (beside the 20 constant strides of ``dev_err_nom``, which have
levelled off by stride 14). On the device both laws use the reference's own phase as the
stride clock (``--strikes phase``); the error-driven memory starts at the model's D_d
(``--ilc-start model``).

``python examples/walking_on_device.py DIR`` runs what ``DIR`` does not hold yet (each run
writes ``DIR/<name>/metrics.json`` through ``python -m robots.prosthesis.run --out``), then
writes the per-stride RMSE of every run to ``docs/figures/walking_device_human.json`` and
the figure ``docs/figures/walking_device_human.png`` (RMSE per stride, both laws, nominal
and P +30 %). The gallery's ``plot_learning_while_walking`` plots the same JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from robots.prosthesis import run as leg_run

HERE = Path(__file__).resolve().parent
FIGURES = HERE.parent / "docs" / "figures"

DEVICE = ["--device", "osl", "--estimator", "ekf", "--gains", "device"]
HUMAN = ["--reference", "human", "--strikes", "phase"]
ERROR = ["--learning", "error", "--ilc-start", "model"]
PAPER = ["--learning", "paper"]
P13 = ["--perturb", "all=1.3"]

#: name → the command's options.
RUNS = {
    "dev_err_nom": [*HUMAN, *ERROR, "--walk", "20", *DEVICE],
    "dev_paper_nom": [*HUMAN, *PAPER, "--walk", "20", *DEVICE],
    "dev_err_p13": [*HUMAN, *ERROR, "--walk", "20", *DEVICE, *P13],
    "dev_paper_p13": [*HUMAN, *PAPER, "--walk", "20", *DEVICE, *P13],
    "ideal_err_30": ["--reference", "human", "--learning", "error", "--walk", "30"],
    "ideal_err_30v": ["--reference", "human", "--learning", "error", "--walk", "30",
                      "--stride-variation", "0.03"],
    "ideal_err_30_ph": [*HUMAN, "--learning", "error", "--walk", "30"],
    "ideal_err_30v_ph": [*HUMAN, "--learning", "error", "--walk", "30",
                         "--stride-variation", "0.03"],
    "dev_err_30v": [*HUMAN, *ERROR, "--walk", "30", *DEVICE, "--stride-variation", "0.03"],
}  # fmt: skip

PANELS = (("nominal leg", "nom"), ("all P +30 %", "p13"))
JOINTS = ("RMSE1 / 0.02 m", "RMSE2 [rad]", "RMSE3 [rad]")


def summary(metrics: dict, argv: list[str]) -> dict:
    """What the docs and the gallery need of one run."""
    strides = metrics["strides"]
    out = {
        "command": "python -m robots.prosthesis.run " + " ".join(argv),
        "rmse1_normalized": [s["rmse1_normalized"] for s in strides],
        "rmse": [s["rmse"] for s in strides],
        "saturation_fraction": [s["saturation_fraction"] for s in strides],
        "duration": [s["duration"] for s in strides],
    }
    learning = metrics.get("learning", {})
    design = learning.get("design")
    if design is not None:
        keys = ("gain", "convergence_factor", "q_cutoff_hz", "lead", "norm_weights", "search",
                "fallback", "bounded_by")  # fmt: skip
        out["design"] = {k: design[k] for k in keys}
    out["events"] = learning.get("events", [])
    return out


def figure(data: dict, path: Path) -> None:
    """RMSE per stride of both laws, nominal and P +30 %, one row per plant."""
    fig, axes = plt.subplots(2, 3, figsize=(10, 5.6), sharex=True)
    for row, (title, key) in zip(axes, PANELS, strict=True):
        for law, style in (("err", "o-"), ("paper", "s--")):
            run = data[f"dev_{law}_{key}"]
            k = range(1, len(run["rmse"]) + 1)
            label = "error-driven ILC" if law == "err" else "rule (27) per stride"
            series = (run["rmse1_normalized"], *zip(*[r[1:] for r in run["rmse"]], strict=True))
            for ax, values in zip(row, series, strict=True):
                ax.semilogy(k, values, style, ms=3, label=label)
        for ax, name in zip(row, JOINTS, strict=True):
            ax.set_title(f"{name}, {title}", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("stride")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Human gait on the OSL-class device (EKF, device-aware gains)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Run what is missing, write the JSON and the figure."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("runs", type=Path, help="directory of the runs (created if missing)")
    args = parser.parse_args(argv)
    data = {}
    for name, options in RUNS.items():
        out = args.runs / name
        if not (out / "metrics.json").exists():
            code = leg_run.main([*options, "--out", str(out)])
            if code != 0:
                return code
        data[name] = summary(json.loads((out / "metrics.json").read_text()), options)
    FIGURES.mkdir(parents=True, exist_ok=True)
    (FIGURES / "walking_device_human.json").write_text(json.dumps(data, indent=1) + "\n")
    figure(data, FIGURES / "walking_device_human.png")
    print(f"wrote {FIGURES / 'walking_device_human.json'} and walking_device_human.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
