"""The meshcat server of ``hybridopt view``: meshcat's own bridge (web page, websocket, ZMQ commands), with the web
server bound to one address and the process tied to the viewer that started it.

meshcat's stock server binds its web port on every interface (tornado's default) while it prints a 127.0.0.1
URL, and it is started in a session of its own, so a viewer killed without its cleanup leaves it running (the
next one then moves to the next port). Here the web server listens on ``--host`` only (127.0.0.1 unless asked),
ZMQ commands stay on the loopback interface whatever the host, and the server dies with ``--parent``.

    python -m hybridopt.viz.meshcat_server --parent PID [--host 127.0.0.1]

prints ``zmq_url=...`` and ``web_url=...`` (what meshcat's client reads), then serves until it is killed.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import sys

import tornado.web
from meshcat.servers.zmqserver import ZMQWebSocketBridge

from hybridopt.interrupts import die_with_parent

DEFAULT_HOST = "127.0.0.1"


def url_host(host: str) -> str:
    """``host`` as a URL writes it (an IPv6 address in brackets)."""
    return f"[{host}]" if ":" in host else host


class LoopbackBridge(ZMQWebSocketBridge):
    """meshcat's bridge with its web server on ``web_host`` only and its ZMQ socket on 127.0.0.1."""

    def __init__(self, web_host: str = DEFAULT_HOST) -> None:
        self.web_host = web_host
        super().__init__(host="127.0.0.1")  # the host of the ZMQ socket (and, in meshcat, only of the URL)
        self.web_url = f"http://{url_host(web_host)}:{self.fileserver_port}/static/"

    def make_app(self) -> tornado.web.Application:
        app = super().make_app()
        app.listen = functools.partial(app.listen, address=self.web_host)  # meshcat passes the port alone
        return app


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parent", type=int, required=True, help="the viewer's process id: the server dies with it")
    parser.add_argument("--host", default=DEFAULT_HOST, help=f"address of the web server (default {DEFAULT_HOST})")
    args = parser.parse_args(argv)
    die_with_parent(args.parent)
    bridge = LoopbackBridge(args.host)
    print(f"zmq_url={bridge.zmq_url}")
    print(f"web_url={bridge.web_url}", flush=True)
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # the viewer reads only these two lines; later output: stderr
    with contextlib.suppress(KeyboardInterrupt):
        bridge.run()


if __name__ == "__main__":
    main()
