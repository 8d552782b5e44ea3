"""Rerun's own servers: the gRPC server a viewer reads from, and the web viewer's page.

Both run inside this process (Rerun's Rust threads), with no internet: the web viewer's
files ship in the rerun-sdk wheel. The gRPC server keeps what was logged, up to
``memory_limit``, so a browser that connects late sees the run from its start; past the
limit the oldest data is dropped (static data, the trees, never).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from urllib.parse import quote

import rerun as rr

log = logging.getLogger(__name__)

APP_ID = "swarm"
DEFAULT_WEB_PORT = 9090
DEFAULT_GRPC_PORT = 9876


@dataclass(frozen=True)
class ViewServer:
    """Where the view is served: ``web_url`` opens it in a browser."""

    grpc_uri: str  # rerun+http://HOST:PORT/proxy (also for a native `rerun --connect`)
    web_url: str


def web_url(host: str, web_port: int, grpc_port: int) -> str:
    """The page of the web viewer on ``host``, connected to the gRPC server on grpc_port."""
    uri = f"rerun+http://{host}:{grpc_port}/proxy"
    return f"http://{host}:{web_port}/?url={quote(uri, safe='')}"


def new_stream(name: str) -> rr.RecordingStream:
    """A recording stream of its own (not Rerun's global one), named ``name``."""
    return rr.RecordingStream(APP_ID, recording_id=name)


def serve(
    rec: rr.RecordingStream,
    web_port: int = DEFAULT_WEB_PORT,
    grpc_port: int = DEFAULT_GRPC_PORT,
    host: str = "127.0.0.1",
    memory_limit: str = "1GiB",
) -> ViewServer:
    """Serve ``rec`` over gRPC and the web viewer over HTTP; returns the URLs, naming
    ``host`` (the address a browser reaches this machine at)."""
    uri = rec.serve_grpc(grpc_port=grpc_port, server_memory_limit=memory_limit)
    rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=uri)
    port = int(uri.rsplit(":", 1)[1].split("/")[0])  # the one Rerun bound (0: any free)
    server = ViewServer(f"rerun+http://{host}:{port}/proxy", web_url(host, web_port, port))
    log.info("view at %s (data %s)", server.web_url, server.grpc_uri)
    return server
