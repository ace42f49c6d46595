"""rerun's web viewer served offline from the app under ``/rerun/``, and the gRPC server live sessions stream to.

The viewer (HTML, JS and a ~43 MB wasm module) is compiled into rerun-sdk's native module; the
only way to reach it is rerun's own small HTTP server (``rr.start_web_viewer_server``), which
binds every interface on a port of its own and cannot be stopped before the process ends.  So
the first request under ``/rerun/`` starts that server once per process (on
``rerun_web_port``, 0: a free one), fetches the asset over loopback and keeps it in memory;
the page, the viewer and ``/api/recordings/<name>.rrd`` then share the app's origin, so the
viewer opens a recording with ``/rerun/?url=<the .rrd's URL>`` and needs no CORS.

Live following: the first followed session starts a gRPC server (a ``rr.GrpcServerSink`` on a
hub recording stream that logs nothing) on the app's host and ``rerun_grpc_port``; every
followed session's :class:`~app.recording.EpisodeRecorder` connects to it as a client, and the
viewer opens ``/rerun/?url=rerun+http://<host>:<port>/proxy``.  :meth:`RerunViewer.close` (the
app's lifespan) stops that server.  Nothing starts unless it is used, so tests stay fast.
"""

from __future__ import annotations

import re
import socket
import threading
import urllib.error
import urllib.request

import rerun as rr
import rerun_bindings

SERVER_MEMORY_LIMIT = "256MiB"
"""Log data the gRPC server keeps for viewers that connect late (the oldest is dropped past it)."""
_ASSET = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}")
_web_lock = threading.Lock()
_web_url: str | None = None  # rerun's web-viewer server, once per process


class ViewerUnavailable(RuntimeError):
    """The viewer or the gRPC server cannot be offered (turned off, or its port is taken)."""


def _port_is_free(host: str, port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def _free_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def web_viewer_url(port: int = 0) -> str:
    """The loopback URL of rerun's web-viewer server, started on first call (once per process)."""
    global _web_url
    with _web_lock:
        if _web_url is None:
            rr.start_web_viewer_server(port)
            url = rerun_bindings.get_app_url()  # the server's real address, its port included
            _web_url = re.sub(r"^http://[^:/]+", "http://127.0.0.1", url).rstrip("/")
        return _web_url


class RerunViewer:
    """The web viewer's assets and the live gRPC server of one app; each started on first use."""

    def __init__(self, enabled: bool, host: str, grpc_port: int, web_port: int, app_port: int) -> None:
        self.enabled = enabled
        self.host = host
        self.grpc_port = grpc_port
        self.web_port = web_port
        self.app_port = app_port
        self._lock = threading.Lock()
        self._assets: dict[str, tuple[bytes, str]] = {}
        self._hub: rr.RecordingStream | None = None
        self._grpc_url: str | None = None

    def _check(self) -> None:
        if not self.enabled:
            raise ViewerUnavailable("the rerun viewer is off (the server was started with --no-rerun-viewer)")

    def asset(self, name: str) -> tuple[bytes, str]:
        """``(content, media type)`` of a viewer file (``index.html`` for the viewer's page); KeyError if none."""
        self._check()
        if not _ASSET.fullmatch(name):
            raise KeyError(name)
        with self._lock:
            if name in self._assets:
                return self._assets[name]
        base = web_viewer_url(self.web_port)
        try:
            with urllib.request.urlopen(f"{base}/{'' if name == 'index.html' else name}", timeout=60) as r:
                found = (r.read(), r.headers.get_content_type())
        except urllib.error.HTTPError as e:
            if e.code == 404:
                raise KeyError(name) from None
            raise
        with self._lock:
            self._assets[name] = found
        return found

    def grpc_url(self) -> str:
        """``rerun+http://127.0.0.1:<port>/proxy``: the live server, started on first call."""
        self._check()
        with self._lock:
            if self._grpc_url is None:
                port = self.grpc_port or _free_port(self.host)
                if not _port_is_free(self.host, port):
                    raise ViewerUnavailable(
                        f"the rerun gRPC port {port} is in use; start the server with --rerun-grpc-port 0 "
                        "(a free port) or another port"
                    )
                origins = [f"http://*:{self.app_port}", f"https://*:{self.app_port}"]
                hub = rr.RecordingStream("probing-emergent-semantics-hub", recording_id="hub")
                hub.set_sinks(
                    rr.GrpcServerSink(
                        bind_ip=self.host, port=port, server_memory_limit=SERVER_MEMORY_LIMIT, cors_allow_origin=origins
                    )
                )
                self._hub, self.grpc_port = hub, port
                self._grpc_url = f"rerun+http://127.0.0.1:{port}/proxy"
            return self._grpc_url

    @property
    def live(self) -> bool:
        """Whether the gRPC server is running."""
        return self._grpc_url is not None

    def describe(self) -> dict[str, object]:
        """A JSON summary for the page: whether the viewer is on, and the live server's port once started."""
        return {
            "enabled": self.enabled,
            "viewer": "/rerun/",
            "grpc_port": self.grpc_port if self.live else None,
            "rerun_version": rr.__version__,
        }

    def close(self) -> None:
        """Stop the gRPC server (the web-viewer server lives as long as the process)."""
        with self._lock:
            hub, self._hub, self._grpc_url = self._hub, None, None
        if hub is not None:
            hub.disconnect()
