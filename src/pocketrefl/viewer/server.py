"""A small local web server for the viewer: the static page plus the SVBRDF's data.

Routes: ``/`` and ``/static/*`` (the page, shipped as package data), ``/data.json`` and
``/data.bin`` (:func:`pocketrefl.viewer.data.pack`), ``/pbr.json`` and ``/pbr.bin`` (the glTF
PBR fit, computed on first request; ``/pbr.json`` says ``{"available": false}`` when the export
stage is not installed). It binds to 127.0.0.1 only.
"""

from __future__ import annotations

import json
import os
import threading
from functools import partial
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path

from ..svbrdf import SVBRDF, load
from .data import pack, pbr_pack

__all__ = ["ViewerServer", "serve"]

_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
}


class _State:
    """The served SVBRDF's data, with the PBR fit made once, on demand."""

    def __init__(self, sv: SVBRDF, name: str):
        self.sv = sv
        self.header, self.blob = pack(sv, name=name)
        self._pbr = None
        self._lock = threading.Lock()

    def pbr(self):
        with self._lock:
            if self._pbr is None:
                got = pbr_pack(self.sv)
                self._pbr = ({"available": False}, b"") if got is None else got
                self._pbr[0].setdefault("available", True)
            return self._pbr


class _Handler(BaseHTTPRequestHandler):
    def __init__(self, *args, state: _State, **kw):
        self.state = state
        super().__init__(*args, **kw)

    def log_message(self, fmt, *args):  # quiet: the CLI prints the address once
        pass

    def _send(self, body: bytes, ctype: str, code: int = 200) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self):  # noqa: N802 (http.server's name)
        path = self.path.split("?", 1)[0]
        if path == "/data.json":
            return self._send(json.dumps(self.state.header).encode(), "application/json")
        if path == "/data.bin":
            return self._send(self.state.blob, "application/octet-stream")
        if path in ("/pbr.json", "/pbr.bin"):
            header, blob = self.state.pbr()
            if path == "/pbr.json":
                return self._send(json.dumps(header).encode(), "application/json")
            return self._send(blob, "application/octet-stream")
        name = "index.html" if path in ("/", "/index.html") else path.removeprefix("/static/")
        static = resources.files("pocketrefl.viewer") / "static"
        f = static / name
        if "/" in name or not name or not f.is_file():
            return self._send(b"not found", "text/plain", 404)
        return self._send(f.read_bytes(), _TYPES.get(Path(name).suffix, "application/octet-stream"))


class ViewerServer(ThreadingHTTPServer):
    """The HTTP server; ``url`` is the page's address."""

    daemon_threads = True

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"


def serve(svbrdf: str | os.PathLike[str] | SVBRDF, *, port: int = 0) -> ViewerServer:
    """Make (not start) the viewer's server for an SVBRDF folder; port 0 picks a free one.

    Call ``serve_forever()`` on the result (or run it in a thread) and open ``url``.
    """
    if isinstance(svbrdf, SVBRDF):
        sv, name = svbrdf, "svbrdf"
    else:
        sv, name = load(svbrdf), Path(svbrdf).name
    state = _State(sv, name)
    return ViewerServer(("127.0.0.1", int(port)), partial(_Handler, state=state))
