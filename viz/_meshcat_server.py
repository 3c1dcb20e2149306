"""Meshcat's ZMQ/WebSocket bridge, bound to one host, run as a child process.

Run as a script (``python viz/_meshcat_server.py --host 127.0.0.1 --port 7000``), not
as ``-m viz...``, so that the child imports only meshcat and tornado. Unlike
``meshcat-server``, both the ZMQ socket and the HTTP server listen on ``--host`` only
(meshcat's own server binds HTTP to every interface) and a busy ``--port`` is an error
instead of a silent move to the next port. It never opens a browser.

Protocol on stdout: ``zmq_url=...`` then ``web_url=...`` once ready, or one line
``error=port-in-use`` / ``error=<message>`` and a non-zero exit status.
"""

from __future__ import annotations

import argparse
import errno
import os
import sys

#: Exit status when the requested HTTP port is already taken.
EXIT_PORT_IN_USE = 3


def main() -> int:
    """Start the bridge and serve until killed; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument(
        "--port", type=int, default=None, help="HTTP port (default: first free from 7000)"
    )
    args = parser.parse_args()

    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class LocalBridge(ZMQWebSocketBridge):
        """Bridge whose HTTP server listens on ``self.host`` only."""

        def make_app(self):
            app = super().make_app()
            listen = app.listen
            host = self.host

            def listen_on_host(port, address=None, **kwargs):
                return listen(port, address=host, **kwargs)

            app.listen = listen_on_host
            return app

    try:
        bridge = LocalBridge(host=args.host, port=args.port)
    except OSError as exc:
        if args.port is not None and exc.errno == errno.EADDRINUSE:
            print("error=port-in-use", flush=True)
            return EXIT_PORT_IN_USE
        print(f"error={exc}", flush=True)
        return 1
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    # nobody reads stdout from now on: keep tornado's chatter from filling the pipe
    devnull = open(os.devnull, "w")
    sys.stdout = devnull
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
