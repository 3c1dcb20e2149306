"""The loop's latest state for a viewer in another process (a seqlocked shared slot).

:class:`StateTap` is a memory-mapped file in ``/dev/shm`` holding float64
[seq, t, q (n), r (n)]; :meth:`StateTap.publish` writes it in about 2 µs (seq odd while
writing, even after). :class:`TapReader` — in the viewer's process — copies it and retries
when the seq was odd or changed meanwhile, so it never shows a half-written state. The loop
never waits for the reader and the reader never blocks the loop.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np


def _tap_dir() -> str:
    return "/dev/shm" if os.path.isdir("/dev/shm") else tempfile.gettempdir()


class StateTap:
    """The writer's side: the slot for ``n`` joints (see the module docstring).

    Attributes:
        path: The slot's file (give it to the reader).
    """

    def __init__(self, n: int) -> None:
        self.n = int(n)
        handle, self.path = tempfile.mkstemp(prefix="rbc-tap-", suffix=".slot", dir=_tap_dir())
        os.close(handle)
        self.mapping = np.memmap(self.path, dtype=np.float64, mode="w+", shape=(2 + 2 * self.n,))
        self.data = self.mapping.view(np.ndarray)  # plain slices: no memmap Python code
        self.data[:] = np.nan
        self.data[0] = 0.0

    def publish(self, t: float, q: np.ndarray, r: np.ndarray) -> None:
        """Write time ``t`` [s], positions ``q`` (n,) and reference ``r`` (n,)."""
        data, n = self.data, self.n
        seq = data[0]
        data[0] = seq + 1.0
        data[1] = t
        data[2 : 2 + n] = q
        data[2 + n :] = r
        data[0] = seq + 2.0

    def close(self) -> None:
        """Remove the slot (a reader keeps its mapping until it closes)."""
        del self.data, self.mapping
        if os.path.exists(self.path):
            os.unlink(self.path)


class TapReader:
    """The viewer's side of a :class:`StateTap`.

    Args:
        path: The slot's file.
        n: Number of joints.
    """

    def __init__(self, path: str, n: int) -> None:
        self.n = int(n)
        self.data = np.memmap(path, dtype=np.float64, mode="r", shape=(2 + 2 * self.n,))

    def latest(self) -> tuple[float, np.ndarray, np.ndarray] | None:
        """(t [s], q (n,), r (n,)) last published, or None before the first one."""
        n = self.n
        for _ in range(100):
            seq = self.data[0]
            if seq % 2.0:
                continue
            copy = np.array(self.data)
            if self.data[0] == seq:
                if seq == 0.0:
                    return None
                return float(copy[1]), copy[2 : 2 + n], copy[2 + n :]
        return None
