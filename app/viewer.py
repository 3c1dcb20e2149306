"""Show a finished run: a self-contained animated HTML page and/or a live Meshcat view."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence

from app.result import ExperimentResult


def show(
    result: ExperimentResult,
    *,
    html: str | os.PathLike | None = None,
    live: bool = False,
    port: int | None = None,
    package_dirs: Sequence[str] | None = None,
    loop: bool = False,
    trial: int | None = None,
    notice: Callable[[str], None] = print,
) -> None:
    """Write the page of one trial (or of the walk) and/or serve the live view of it.

    Args:
        result: The run.
        html: Page to write, or None.
        live: Serve a Meshcat view on 127.0.0.1 and play the run (until it is closed).
        port: Port of the Meshcat server (None: a free one).
        package_dirs: Folders searched for ``package://`` meshes.
        loop: Loop the live playback.
        trial: Trial to show, 0-based (None: the last; a walk has one).
        notice: Called with each message (the page written, the viewer's URL).
    """
    from viz import serve, write_html

    run = result.run
    sim = result.final_result if trial is None or result.walked else run.trials[trial].result
    playback = result.experiment.definition.playback(result.experiment, sim)
    robot = result.experiment.plant_robot
    if html is not None:
        write_html(robot, playback, html, package_dirs=package_dirs, notice=notice)
        notice(f"animated page written to {html}")
    if live:
        serve(
            robot,
            playback,
            port=port,
            loop=loop,
            package_dirs=package_dirs,
            announce=notice,
            notice=notice,
        ).close()
