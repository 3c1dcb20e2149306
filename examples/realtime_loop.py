"""
The real-time loop against the simulated device
===============================================

Runs the leg at 1 kHz in the soft real-time loop (:mod:`realtime`) against the simulated
OSL-class device in another process — what ``python -m robots.prosthesis.realtime --log FILE``
does — then reads the flight log back and draws the timing histograms.

The documentation build runs a two-second version of the same loop
(:doc:`plot_realtime_timing`); this script is the longer run with a flight log. A real-time
run measures the machine it runs on (a stall of 20 ms trips the loop's watchdog, as it
must), so run it yourself, on a quiet machine, from the project root::

    python examples/realtime_loop.py --duration 10 --out rt_example

On Linux, ``--priority 50 --cpu 1 --device-cpu 0`` (``SCHED_FIFO``, needs the privilege)
keeps other jobs off the loop. A run that a supervisor rule stops early still leaves a
complete log; the figure then shows the ticks that ran, and the summary names the rule.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from robots.prosthesis import realtime as leg_realtime


def timing_figure(tick, wake_ns, sample_ns, sent_ns, title: str) -> tuple[plt.Figure, dict]:
    """Histograms of the loop period and the tick compute time of one run.

    Args:
        tick: The loop tick of each row (a flight log's ``tick`` column or
            :attr:`realtime.loop.TickRecord.tick`).
        wake_ns: When each tick woke [ns] (any origin common to the three).
        sample_ns: When each tick had its sample in hand [ns].
        sent_ns: When each tick sent its command [ns].
        title: The figure's title.

    Returns:
        The figure, and ``ticks`` (timed rows) and the medians ``period_us``,
        ``compute_us``.
    """
    timed = np.asarray(tick) > 0  # tick 0 is computed before the start, off the clock
    period = np.diff(np.asarray(wake_ns)[timed]) / 1e3  # [µs]
    compute = (np.asarray(sent_ns) - np.asarray(sample_ns))[timed] / 1e3  # [µs]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.2))
    ax1.hist(period, bins=60, color="C0")
    ax1.set_xlabel("loop period: wake-up to wake-up [µs]")
    ax1.set_ylabel("ticks")
    ax1.set_yscale("log")
    ax2.hist(compute, bins=60, color="C1")
    ax2.axvline(1000.0, color="k", ls="--", lw=1, label="1 ms period")
    ax2.set_xlabel("tick compute: sample in hand → command sent [µs]")
    ax2.set_yscale("log")
    ax2.legend()
    fig.suptitle(title)
    fig.tight_layout()
    summary = {
        "ticks": int(timed.sum()),
        "period_us": float(np.median(period)) if len(period) else float("nan"),
        "compute_us": float(np.median(compute)) if len(compute) else float("nan"),
    }
    return fig, summary


def main(argv: list[str] | None = None) -> int:
    """Run the loop for ``--duration`` s, write ``flight_log.parquet`` and ``timing.png``."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="run length [s]")
    parser.add_argument("--out", type=Path, default=Path("rt_example"), help="output folder")
    parser.add_argument("--priority", help="SCHED_FIFO priority of the loop")
    parser.add_argument("--cpu", help="the loop's CPU")
    parser.add_argument("--device-cpu", help="the simulated device's CPU")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "flight_log.parquet"
    command = ["--backend", "sim", "--duration", str(args.duration), "--log", str(log)]
    for option in ("priority", "cpu", "device_cpu"):
        value = getattr(args, option)
        if value is not None:
            command += [f"--{option.replace('_', '-')}", value]
    status = leg_realtime.main(command)  # 0: the end; 1: a supervisor rule stopped it
    rows = pd.read_parquet(log)
    title = f"{len(rows)} ticks at 1 kHz, EKF, simulated OSL-class device"
    fig, summary = timing_figure(
        rows["tick"], rows["wake_ns"], rows["sample_ns"], rows["sent_ns"], title
    )
    fig.savefig(args.out / "timing.png", dpi=100)
    plt.close(fig)
    print(
        f"exit status {status}; {summary['ticks']} ticks, median period "
        f"{summary['period_us']:.1f} µs, median tick compute {summary['compute_us']:.0f} µs; "
        f"figure {args.out / 'timing.png'}"
    )
    return 0 if status in (0, 1) else status


if __name__ == "__main__":
    sys.exit(main())
