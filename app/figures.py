"""Robot-agnostic figures of a run: the learning curve per stride of a walk."""

from __future__ import annotations

import os


def stride_curve_figure(
    runs: dict[str, list[dict]],
    path: str | os.PathLike,
    joint_names: tuple[str, ...] | list[str],
    normalised_first: bool = False,
    learning: dict | None = None,
) -> None:
    """Learning curve per stride: RMSE and feedback RMSU of every joint, every run.

    Args:
        runs: Label → per-stride metric dicts (``WalkRun.metrics_dict()["strides"]``).
        path: PNG file.
        joint_names: Names of the joints (one panel row each).
        normalised_first: The first joint's RMSE is plotted as ``rmse1_normalized``.
        learning: One run's learning report (:func:`learning_report`): a third column
            shows what each stride changed in the learned feedforward and its drift from
            the anchor stride.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    n = len(joint_names)
    cols = 2 if learning is None else 3
    fig, axes = plt.subplots(n, cols, figsize=(5 * cols, 2.4 * n + 0.6), sharex=True, squeeze=False)
    for label, strides in runs.items():
        k = [m["stride"] for m in strides]
        for j in range(n):
            if j == 0 and normalised_first:
                rmse = [m["rmse1_normalized"] for m in strides]
            else:
                rmse = [m["rmse"][j] for m in strides]
            axes[j, 0].semilogy(k, rmse, "o-", ms=3, label=label)
            axes[j, 1].semilogy(k, [m["rmsu_feedback"][j] for m in strides], "o-", ms=3)
    if learning is not None:
        # closed stride i (0: the run's start before the first strike) changed the memory
        # used from stride i + 1 on; skipped strides change nothing and are not drawn
        strikes = list(enumerate(learning["heel_strikes"]))
        for j, name in enumerate(joint_names):
            ax = axes[j, 2]
            step = [(i, h["change_rms"][j]) for i, h in strikes if h["change_rms"][j] > 0]
            drift = [(i, h["drift_rms"][j]) for i, h in strikes
                     if h["drift_rms"] and h["drift_rms"][j] > 0]  # fmt: skip
            curves = ((step, "o-", "change after the stride"),
                      (drift, "s-", "drift from the anchor stride"))  # fmt: skip
            for points, style, label in curves:
                if points:
                    ax.semilogy(*zip(*points, strict=True), style, ms=3, label=label)
            ax.set_ylabel(f"learned feedforward {name}, RMS", fontsize=8)
        axes[0, 2].legend(fontsize=7)
    for j, name in enumerate(joint_names):
        suffix = " / normalisation" if j == 0 and normalised_first else ""
        axes[j, 0].set_ylabel(f"RMSE {name}{suffix}", fontsize=8)
        axes[j, 1].set_ylabel(f"feedback RMSU {name}", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("stride")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle("continuous walking: per-stride tracking error and feedback effort", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
