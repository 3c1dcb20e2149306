"""
Real-time timing: two seconds of the loop at 1 kHz
==================================================

The leg's law (ILC + PD-SDRE + SMC, device-aware gains, the Riccati gain solved after each
command is sent) and the EKF run in the soft real-time loop of :mod:`realtime` at 1 kHz,
against the simulated OSL-class device in another process — the same experiment as
``python -m robots.prosthesis.realtime --duration 2``. The histograms are this run's own
clock readings, taken on the machine that built this page.

**The scheduler.** The run asks for ``SCHED_FIFO`` priority 50 for the loop and the
device (``RealtimeSpec(priority=50)``, ``--priority 50`` on the command line): a machine
busy with other jobs then still gives the loop its deadlines. Without the privilege (root,
``CAP_SYS_NICE`` or an ``rtprio`` limit) the loop runs under the normal scheduler, and on a
busy machine a host stall of 20 ms or more makes the supervisor's rules (``watchdog``,
``loop_overrun``, ``estimator_divergence``) stop the run safely, as they must: the figure
then shows the ticks that ran, and the report names the rule. :doc:`realtime_loop` is the
longer run with a flight log; :doc:`/benchmarks` has timings on a quiet machine.
"""

# %%
# What this machine gives a loop
# ------------------------------
# A sleeper that does no work, woken every 1 ms for one second under the normal scheduler
# (:func:`realtime.clock.wake_latency`): how late the operating system wakes it. Wake-ups
# more than a period late are deadlines no loop on this scheduler could have met.
import os

import matplotlib.pyplot as plt
from realtime_loop import timing_figure  # examples/realtime_loop.py, beside this script

from app import (
    ControllerSpec,
    DeviceSpec,
    EstimatorSpec,
    ExperimentSpec,
    LearningSpec,
    ReferenceSpec,
    RobotSpec,
)
from app.realtime import RealtimeSpec, parts, report, session
from realtime.clock import set_normal_priority, wake_latency
from robots.prosthesis.definition import LEG

host = wake_latency(1.0)
print(
    f"wake-up lateness over {host.periods} periods: p50 {host.p50_us:.0f} µs, "
    f"p99 {host.p99_us:.0f} µs, max {host.max_us:.0f} µs; {host.stalls} stalls of more "
    f"than a period"
)

# %%
# The experiment, and the loop's run
# ----------------------------------

spec = ExperimentSpec(
    robot=RobotSpec(definition=LEG),
    reference=ReferenceSpec(strides=2),  # ≥ the run's 2 s
    controller=ControllerSpec(gains="device", gain_timing="deferred"),
    device=DeviceSpec(model="osl"),  # 14-bit encoders, one tick of delay, 50 Hz actuators
    estimator=EstimatorSpec(name="ekf"),
    learning=LearningSpec(iterations=1),  # one trial: no learned feedforward yet
)
run_parts = parts(spec)
try:
    result = session(run_parts, RealtimeSpec(backend="sim", duration=2.0, priority=50))
    fifo = os.sched_getscheduler(0) == os.SCHED_FIFO  # granted to this process?
finally:
    set_normal_priority()  # the loop ran in this process: back to the normal scheduler
print("scheduler:", "SCHED_FIFO 50" if fifo else "normal (SCHED_FIFO not permitted)")
print(report(result))

# %%
# Loop period and tick compute time
# ---------------------------------
# Left: the time from one wake-up to the next (1000 µs on schedule). Right: the time from
# the sample in hand to the command sent — estimator, law and the write; the deferred
# Riccati solve comes after the send, off this path. Only the ticks that passed the law's
# command count (not the supervisor's damping after a trip), as in the report.
record = result.loop.record
run = record.running
first = result.summary.trips[0]["rule"] if result.summary.trips else "end"
ended = "ran to the end" if first == "end" else f"stopped by {first}"
fig, timing = timing_figure(
    record.tick[run],
    record.wake_ns[run],
    record.sample_ns[run],
    record.sent_ns[run],
    f"{int(run.sum())} ticks at 1 kHz, EKF, simulated OSL-class device ({ended})",
)
print(
    f"median period {timing['period_us']:.1f} µs, median tick compute "
    f"{timing['compute_us']:.0f} µs over {timing['ticks']} ticks"
)
plt.show()
