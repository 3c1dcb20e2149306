"""A local Meshcat server in a child process, pinned to one host and (optionally) port.

``meshcat.Visualizer()`` starts a server too, but binds its HTTP port on every
interface and moves silently to the next port when the default one is taken. This
module runs :mod:`viz._meshcat_server` instead and connects an ordinary
``meshcat.Visualizer`` to it. Nothing here opens a browser or needs a display.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import os
import selectors
import socket
import subprocess
import sys
import tempfile
import time

import meshcat

from rbc.exceptions import PortInUseError, ServerStartError
from viz._meshcat_server import EXIT_PORT_IN_USE

_SERVER_SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_meshcat_server.py")


class MeshcatServer:
    """A running local Meshcat server and a visualizer connected to it.

    Use as a context manager, or call :meth:`close`; the child is also killed at
    interpreter exit.

    Attributes:
        url: Address of the viewer page, e.g. ``http://127.0.0.1:7000/static/``.
        zmq_url: Address of the ZMQ command socket.
        host: Interface both sockets listen on.
        port: HTTP port of the viewer page.
        visualizer: A ``meshcat.Visualizer`` sending to this server.
    """

    def __init__(self, *, host: str = "127.0.0.1", port: int | None = None, timeout: float = 30.0):
        """Start the server and connect to it.

        Args:
            host: Interface to listen on; keep the default to stay local.
            port: HTTP port; ``None`` takes the first free port from 7000.
            timeout: How long to wait for the child to report its URLs [s].

        Raises:
            PortInUseError: If ``port`` is given and already taken.
            ServerStartError: If the child exits or stays silent for ``timeout``.
        """
        self.host = host
        command = [sys.executable, "-u", _SERVER_SCRIPT, "--host", host]
        if port is not None:
            command += ["--port", str(int(port))]
        self._stderr = tempfile.TemporaryFile()
        self._process = subprocess.Popen(
            command,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            start_new_session=True,  # Ctrl-C in a notebook does not kill the server
        )
        atexit.register(self.close)
        try:
            lines = self._read_urls(timeout)
        except BaseException:
            self.close()
            raise
        if "error" in lines:
            status = self._process.wait(timeout=timeout)
            self.close()
            if status == EXIT_PORT_IN_USE and port is not None:
                raise PortInUseError(host, int(port))
            raise ServerStartError(f"Meshcat server failed: {lines['error']}")
        self.zmq_url = lines["zmq_url"]
        self.url = lines["web_url"]
        self.port = int(self.url.rsplit(":", 1)[1].split("/", 1)[0])
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL; callers decide
            window = meshcat.visualizer.ViewerWindow(
                zmq_url=self.zmq_url, start_server=False, server_args=[]
            )
        self.visualizer = meshcat.Visualizer(window=window)
        self._window = window

    def _read_urls(self, timeout: float) -> dict[str, str]:
        """Read ``key=value`` lines from the child until both URLs or an error arrive."""
        lines: dict[str, str] = {}
        buffer = b""
        deadline = time.monotonic() + timeout
        fd = self._process.stdout.fileno()
        with selectors.DefaultSelector() as selector:
            selector.register(fd, selectors.EVENT_READ)
            while not ("web_url" in lines or "error" in lines):
                remaining = deadline - time.monotonic()
                if remaining <= 0.0 or not selector.select(remaining):
                    raise ServerStartError(
                        f"Meshcat server did not report its URL within {timeout} s"
                    )
                chunk = os.read(fd, 4096)  # unbuffered: select() stays truthful
                if not chunk:  # EOF: the child died
                    self._process.wait(timeout=timeout)
                    self._stderr.seek(0)
                    tail = self._stderr.read().decode("utf-8", "replace").strip()
                    raise ServerStartError(
                        f"Meshcat server exited with status {self._process.returncode}: "
                        f"{tail.splitlines()[-1] if tail else 'no message'}"
                    )
                buffer += chunk
                *complete, buffer = buffer.split(b"\n")
                for line in complete:
                    key, _, value = line.decode("utf-8").strip().partition("=")
                    lines[key] = value
        return lines

    @property
    def running(self) -> bool:
        """Whether the child process is still alive."""
        return self._process.poll() is None

    def close(self) -> None:
        """Disconnect and stop the child process (idempotent)."""
        window = getattr(self, "_window", None)
        if window is not None:
            window.zmq_socket.close(linger=0)
            self._window = None
        if self._process.poll() is None:
            self._process.terminate()
            try:
                self._process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
        if self._process.stdout is not None:
            self._process.stdout.close()
        self._stderr.close()
        atexit.unregister(self.close)

    def __enter__(self) -> MeshcatServer:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "running" if self.running else "stopped"
        return f"MeshcatServer(url={getattr(self, 'url', None)!r}, {state})"


def ensure_port_free(host: str, port: int) -> None:
    """Raise PortInUseError now if ``port`` on ``host`` cannot be bound.

    Checked before a long run, so the run is not wasted; the server checks again.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((host, int(port)))
        except OSError:
            raise PortInUseError(host, int(port)) from None
