"""The live viewer process of the real-time commands: the loop's tap → a Meshcat view.

``python -m app.live_view --urdf PATH --tap FILE --n N`` (started by
:func:`start_viewer`) reads the loop's latest state from its shared slot
(:class:`realtime.tap.TapReader`) and shows it at ~30 fps (:func:`viz.live.stream`). It is
a process of its own: sending frames to Meshcat never runs inside the loop's process (no
GIL shared with the tick). It prints the viewer's URL as its first line and ends when its
stdin closes (the command ended).
"""

from __future__ import annotations

import argparse
import os
import select
import subprocess
import sys

import numpy as np

from rbc.model import RobotModel
from realtime.tap import TapReader
from viz.live import stream


def start_viewer(
    urdf: str,
    tap_path: str,
    q0: np.ndarray,
    *,
    port: int | None = None,
    plane_height: float | None = None,
    belt_speed: float = 0.0,
    timeout: float = 60.0,
) -> tuple[subprocess.Popen, str]:
    """Start the viewer process; returns it and its URL line (once the scene is up)."""
    argv = [
        sys.executable,
        "-m",
        "app.live_view",
        "--urdf",
        os.fspath(urdf),
        "--tap",
        tap_path,
        "--q0",
        *map(repr, map(float, q0)),
    ]
    if port is not None:
        argv += ["--port", str(port)]
    if plane_height is not None:
        argv += ["--plane-height", repr(float(plane_height)), "--belt-speed", repr(belt_speed)]
    process = subprocess.Popen(
        argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    ready, _, _ = select.select([process.stdout], [], [], timeout)
    line = process.stdout.readline().strip() if ready else ""
    if not line:
        process.kill()
        error = process.stderr.read().strip().splitlines()
        raise RuntimeError(f"the viewer did not start: {error[-1] if error else 'no message'}")
    return process, line


def main(argv: list[str] | None = None) -> int:
    """Entry point of the viewer process."""
    p = argparse.ArgumentParser(prog="python -m app.live_view")
    p.add_argument("--urdf", required=True)
    p.add_argument("--tap", required=True)
    p.add_argument("--q0", type=float, nargs="+", required=True)
    p.add_argument("--port", type=int, default=None)
    p.add_argument("--plane-height", type=float, default=None)
    p.add_argument("--belt-speed", type=float, default=0.0)
    args = p.parse_args(argv)
    robot = RobotModel.from_urdf(args.urdf)
    reader = TapReader(args.tap, robot.n)

    def parent_gone() -> bool:
        ready, _, _ = select.select([sys.stdin], [], [], 0.0)
        return bool(ready) and not os.read(sys.stdin.fileno(), 1024)

    stream(
        robot,
        reader.latest,
        np.array(args.q0),
        port=args.port,
        plane_height=args.plane_height,
        belt_speed=args.belt_speed,
        announce=lambda text: print(text, flush=True),
        stop=parent_gone,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
