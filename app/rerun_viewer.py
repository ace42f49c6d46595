"""rerun's web viewer served offline from the app under ``/rerun/``, and the gRPC server live sessions stream to.

The viewer (an ``index.html``, its JS and a ~43 MB wasm module) is compiled into rerun's native
code, and the only way to reach it is rerun's own small HTTP server, which cannot be stopped
before its process ends (and which the SDK's ``rr.start_web_viewer_server`` binds to every
interface).  So the app never starts it: the first ``/rerun/`` request runs
``python -m app.rerun_viewer --fetch DIR`` once, a short-lived subprocess that starts the
``rerun`` command-line program of the rerun-sdk wheel bound to 127.0.0.1 on free ports
(:func:`viewer_server_command`), downloads ``index.html`` and every file it references (followed
through the JS and CSS it loads), writes them to a temporary folder beside ``DIR``, renames it to
``DIR``, stops the server and exits: rerun's loopback port is open for those one or two seconds,
once per cache.  The
cache (by default ``~/.cache/probing-emergent-semantics/rerun-viewer-<rerun version>/``, or
``--rerun-viewer-cache``) makes every later start instant; the app serves ``/rerun/<name>``
from its files.  The page, the viewer and ``/api/recordings/<name>.rrd`` share the app's
origin, so the viewer opens a recording with ``/rerun/?url=<the .rrd's URL>`` and needs no CORS.

Live following: each followed session gets a gRPC server of its own (a ``rr.GrpcServerSink`` on a
hub recording stream that logs nothing) on loopback, on ``rerun_grpc_port`` for the first one while it is free
and on a free port otherwise; the session's :class:`~app.recording.EpisodeRecorder` connects to it as a client,
and the viewer opens ``/rerun/?url=rerun+http://<the app's host:port>/proxy``, which the app relays to the server
of the session the request may read (:mod:`app.routes.rerun_relay`).  One server per session, because a rerun
0.41 gRPC server hands every stream it holds to every reader and has no access control of its own; it answers on
loopback only, where every local user can still read it (a limit of rerun, stated in docs/app.md).
:meth:`RerunViewer.stop_live` stops a session's server, :meth:`RerunViewer.close` (the app's lifespan) all.
Nothing starts unless it is used, so tests stay fast.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import queue
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from collections import deque
from collections.abc import Sequence
from pathlib import Path

import rerun as rr

SERVER_MEMORY_LIMIT = "64MiB"
"""Log data each session's gRPC server keeps for viewers that connect late (the oldest is dropped past it)."""
MANIFEST = ".manifest.json"
"""The cache's list of files, written last: a folder without it is not a (complete) viewer cache."""
FETCH_TIMEOUT_SECONDS = 120.0
"""Longest the fetch subprocess may take (it takes about 2 s: Python, rerun's server, 43 MB over loopback)."""
RETRY_SECONDS = 30.0
"""After a failed fetch, ``/rerun/`` answers with that failure for this long before fetching again."""
MAX_FILES = 64
"""Most files a viewer may have (rerun 0.41's has 5): a guard against a page that references without end."""
MEDIA_TYPES = {
    ".html": "text/html",
    ".js": "text/javascript",
    ".mjs": "text/javascript",
    ".wasm": "application/wasm",  # what lets a browser compile the module while it streams in
    ".css": "text/css",
    ".json": "application/json",
    ".webmanifest": "application/manifest+json",
    ".png": "image/png",
    ".ico": "image/x-icon",
    ".svg": "image/svg+xml",
}
_TEXT = {".html", ".js", ".mjs", ".css", ".json", ".webmanifest", ".svg"}  # files searched for references
_ASSET = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}")
# A quoted (or url()-wrapped) plain file name, optionally "./"-prefixed: src="re_viewer.js",
# fetch("./re_viewer_bg.wasm").  Names with a folder, a scheme or a leading "/" are not the viewer's.
_REFERENCE = re.compile(
    r"""(?<=["'`(])(?:\./)?([A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}\.(?:"""
    + "|".join(s[1:] for s in sorted(MEDIA_TYPES))
    + r"""))(?=["'`)?#])"""
)


class ViewerUnavailable(RuntimeError):
    """The viewer or the gRPC server cannot be offered (turned off, or its port is taken)."""


class ViewerFetchError(RuntimeError):
    """The viewer's files are not in the cache and fetching them failed; the message says why."""


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME`` (else ``~/.cache``) ``/probing-emergent-semantics/rerun-viewer-<rerun version>``."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "probing-emergent-semantics" / f"rerun-viewer-{rr.__version__}"


def media_type(name: str) -> str:
    """The media type a viewer file is served with (by its suffix; ``application/octet-stream`` if unknown)."""
    return MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


def references(text: str) -> set[str]:
    """The plain, relative file names a page, script or style sheet refers to (``./x.wasm`` gives ``x.wasm``)."""
    return {m.group(1) for m in _REFERENCE.finditer(text)}


def read_manifest(folder: Path) -> dict | None:
    """The cache's manifest if ``folder`` holds this rerun version's complete viewer, else None."""
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
        files = manifest["files"]
        if manifest["rerun_version"] != rr.__version__ or "index.html" not in files:
            return None
        if any((folder / name).stat().st_size != size for name, size in files.items()):
            return None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return manifest


# ---------------------------------------------------------------------- fetching (in the subprocess)
def _get(url: str, timeout: float) -> bytes | None:
    """The body at ``url``; None on a 404 (the page names something the server lacks)."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as r:
            return r.read()
    except urllib.error.HTTPError as e:
        if e.code == 404:
            return None
        raise ViewerFetchError(f"GET {url} answered {e.code} {e.reason}") from None
    except (urllib.error.URLError, OSError) as e:
        raise ViewerFetchError(f"GET {url} failed: {getattr(e, 'reason', e)}") from None


def download_viewer(base_url: str, dest: Path, timeout: float = 30.0) -> dict:
    """Download a web viewer from ``base_url`` into ``dest``, atomically; its manifest.

    ``index.html`` and every file it references, transitively through the text files, are read
    into memory, written to a temporary folder beside ``dest`` and that folder renamed to ``dest``,
    so ``dest`` is either absent, an earlier complete cache, or the new one.  A referenced name the
    server does not have (rerun's JS names a wasm import module ``./re_viewer_bg.js``) is skipped
    and listed under ``not_found``.  A page without a ``.wasm`` is not rerun's viewer: refused.
    """
    base = base_url.rstrip("/")
    files: dict[str, bytes] = {}
    not_found: list[str] = []
    queue = deque(["index.html"])
    while queue:
        name = queue.popleft()
        if name in files or name in not_found:
            continue
        if len(files) >= MAX_FILES:
            raise ViewerFetchError(f"the viewer at {base} references more than {MAX_FILES} files")
        body = _get(f"{base}/{name}", timeout)
        if body is None:
            if name == "index.html":
                raise ViewerFetchError(f"{base}/index.html: not found (is this rerun's web-viewer server?)")
            not_found.append(name)
            continue
        files[name] = body
        if Path(name).suffix.lower() in _TEXT:
            queue.extend(sorted(references(body.decode("utf-8", errors="replace")) - set(files)))
    if not any(name.endswith(".wasm") for name in files):
        raise ViewerFetchError(f"the viewer at {base} references no .wasm file (found {sorted(files)})")
    manifest = {
        "rerun_version": rr.__version__,
        "fetched": dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        "files": {name: len(body) for name, body in sorted(files.items())},
        "not_found": sorted(not_found),
    }
    _install(dest, files, manifest)
    return manifest


def _install(dest: Path, files: dict[str, bytes], manifest: dict) -> None:
    """Write ``files`` and the manifest (last) to a temporary folder beside ``dest``, then rename it to ``dest``."""
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent))
    except OSError as e:
        raise ViewerFetchError(f"cannot write the viewer cache {dest}: {e}") from None
    old: Path | None = None
    try:
        for name, body in files.items():
            (tmp / name).write_bytes(body)
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1))
        if dest.exists():
            if read_manifest(dest) is not None:
                return  # another process finished first: keep its copy
            if not (dest / MANIFEST).is_file() and any(dest.iterdir()):
                raise ViewerFetchError(
                    f"{dest} exists and is not a rerun viewer cache (it has no {MANIFEST}); "
                    "remove it or start the server with --rerun-viewer-cache DIR"
                )
            old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".old", dir=dest.parent))
            dest.rename(old / "stale")  # an empty folder, or a cache of another version or with files gone
        try:
            tmp.rename(dest)
        except OSError:
            if read_manifest(dest) is None:  # not a concurrent fetch that won the rename
                raise
    except OSError as e:
        raise ViewerFetchError(f"cannot write the viewer cache {dest}: {e}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # gone already once renamed
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def viewer_server_command() -> list[str]:
    """The ``rerun`` program of the rerun-sdk wheel serving its web viewer (and an idle gRPC server) on loopback."""
    import rerun_cli

    program = Path(rerun_cli.__file__).with_name("rerun")
    return [str(program), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", "0", "--port", "0"]


_HOSTING = re.compile(r"web-viewer at (http://127\.0\.0\.1:\d+)")


def fetch_from_rerun(dest: Path, timeout: float = 30.0) -> dict:
    """Run rerun's viewer server on loopback, download its viewer into ``dest``, stop it (the subprocess's job)."""
    server = subprocess.Popen(
        viewer_server_command(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True
    )
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in server.stdout], daemon=True).start()
    try:
        deadline, url, seen = time.monotonic() + timeout, None, deque(maxlen=5)
        while url is None:
            try:
                line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise ViewerFetchError(
                    f"rerun's viewer server said nothing of its address in {timeout:.0f} s"
                ) from None
            seen.append(line.strip())
            match = _HOSTING.search(line)
            url = match.group(1) if match else None
            if url is None and server.poll() is not None:
                raise ViewerFetchError(f"rerun's viewer server stopped: {' | '.join(seen)}")
        return download_viewer(url, dest)
    finally:
        server.terminate()
        try:
            server.wait(5)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()


def fetch_in_subprocess(dest: Path, timeout: float = FETCH_TIMEOUT_SECONDS) -> dict:
    """Fill the cache ``dest`` by ``python -m app.rerun_viewer --fetch dest``; its manifest, else ViewerFetchError."""
    command = [sys.executable, "-m", "app.rerun_viewer", "--fetch", str(dest)]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise ViewerFetchError(f"fetching rerun's web viewer into {dest} took over {timeout:.0f} s") from None
    except OSError as e:
        raise ViewerFetchError(f"cannot run {' '.join(command)}: {e}") from None
    manifest = read_manifest(dest)
    if done.returncode != 0 or manifest is None:
        lines = [line for line in done.stderr.splitlines() if "WARN" not in line]  # rerun's 404 warnings
        why = lines[-1].removeprefix("python -m app.rerun_viewer: ") if lines else f"exit status {done.returncode}"
        raise ViewerFetchError(f"fetching rerun's web viewer into {dest} failed: {why}")
    return manifest


# ---------------------------------------------------------------------- the app's side
class RerunViewer:
    """The web viewer's cached files and the live gRPC server of one app; each made on first use."""

    def __init__(
        self, enabled: bool, host: str, grpc_port: int, app_port: int, cache_dir: str | Path | None = None
    ) -> None:
        self.enabled = enabled
        self.host = host
        self.grpc_port = grpc_port
        self.app_port = app_port
        self.cache_dir = Path(cache_dir).expanduser() if cache_dir else default_cache_dir()
        self._lock = threading.Lock()
        self._fetch_lock = threading.Lock()
        self._files: dict[str, int] | None = None
        self._failure: tuple[float, str] | None = None  # (monotonic time, message) of the last failed fetch
        self._servers: dict[str, tuple[rr.RecordingStream, int]] = {}  # session id -> (hub stream, its port)

    def _check(self) -> None:
        if not self.enabled:
            raise ViewerUnavailable("the rerun viewer is off (the server was started with --no-rerun-viewer)")

    def _viewer_files(self) -> dict[str, int]:
        """The cache's files, fetched on first call if it has none (blocking: call it from a worker thread)."""
        with self._fetch_lock:
            if self._files is None:
                manifest = read_manifest(self.cache_dir)
                if manifest is None:
                    if self._failure is not None and time.monotonic() - self._failure[0] < RETRY_SECONDS:
                        raise ViewerFetchError(self._failure[1])
                    try:
                        manifest = fetch_in_subprocess(self.cache_dir)
                    except ViewerFetchError as e:
                        self._failure = (time.monotonic(), f"{e} (tried again {RETRY_SECONDS:.0f} s after a failure)")
                        raise ViewerFetchError(self._failure[1]) from None
                self._files = manifest["files"]
            return self._files

    def asset(self, name: str) -> tuple[Path, str]:
        """``(path, media type)`` of a viewer file (``index.html`` for its page); KeyError if there is none.

        ViewerFetchError if the cache is empty and cannot be filled, or has lost the file.
        """
        self._check()
        if not _ASSET.fullmatch(name) or name not in self._viewer_files():
            raise KeyError(name)
        path = self.cache_dir / name
        if not path.is_file():
            with self._fetch_lock:
                self._files = None  # read again (and fetched again: the manifest's sizes no longer match)
            raise ViewerFetchError(f"{path} is gone from the viewer cache; reload the page to fetch it again")
        return path, media_type(name)

    def serve_live(self, session_id: str) -> str:
        """``rerun+http://127.0.0.1:<port>/proxy``: the gRPC server of ``session_id`` alone, started on first call."""
        self._check()
        with self._lock:
            if session_id not in self._servers:
                taken = {port for _, port in self._servers.values()}
                wanted = self.grpc_port
                port = wanted if wanted and wanted not in taken and _port_is_free(self.host, wanted) else 0
                port = port or _free_port(self.host)
                hub = rr.RecordingStream("probing-emergent-semantics-hub", recording_id=f"hub-{session_id}")
                try:
                    hub.set_sinks(
                        rr.GrpcServerSink(
                            bind_ip=self.host, port=port, server_memory_limit=SERVER_MEMORY_LIMIT,
                            cors_allow_origin=cors_origins(self.app_port),
                        )
                    )  # fmt: skip
                except Exception as e:  # noqa: BLE001 -- rerun raises its own errors for a port it cannot bind
                    raise ViewerUnavailable(f"rerun's gRPC server could not start on port {port}: {e}") from None
                self._servers[session_id] = (hub, port)
            return f"rerun+http://127.0.0.1:{self._servers[session_id][1]}/proxy"

    def live_port(self, session_id: str) -> int | None:
        """The port of the session's live gRPC server, None if it is not followed live."""
        with self._lock:
            server = self._servers.get(session_id)
        return None if server is None else server[1]

    def stop_live(self, session_id: str) -> None:
        """Stop the session's gRPC server (its port is freed)."""
        with self._lock:
            server = self._servers.pop(session_id, None)
        if server is not None:
            server[0].disconnect()

    @property
    def live(self) -> bool:
        """Whether any session's gRPC server is running."""
        with self._lock:
            return bool(self._servers)

    def describe(self) -> dict[str, object]:
        """A JSON summary for the page: whether the viewer is on (no session's port: those are its own)."""
        return {"enabled": self.enabled, "viewer": "/rerun/", "rerun_version": rr.__version__}

    def close(self) -> None:
        """Stop every gRPC server."""
        with self._lock:
            servers, self._servers = list(self._servers.values()), {}
        for hub, _ in servers:
            hub.disconnect()


def cors_origins(app_port: int) -> list[str]:
    """Origins the gRPC server lets read it besides rerun's own defaults (localhost, rerun.io): the app's pages."""
    return [f"http://127.0.0.1:{app_port}", f"http://localhost:{app_port}"]  # not "any host on that port"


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


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m app.rerun_viewer --fetch DIR``: fill a viewer cache from rerun's bundled viewer, then exit."""
    p = argparse.ArgumentParser(
        prog="python -m app.rerun_viewer",
        description="Copy rerun's bundled web viewer into a cache folder (rerun's server runs meanwhile), then exit.",
    )
    p.add_argument("--fetch", metavar="DIR", required=True, help=f"the cache folder (e.g. {default_cache_dir()})")
    a = p.parse_args(argv)
    try:
        manifest = fetch_from_rerun(Path(a.fetch).expanduser())
    except ViewerFetchError as e:
        print(f"python -m app.rerun_viewer: {e}", file=sys.stderr)
        raise SystemExit(1) from None
    print(json.dumps(manifest))


if __name__ == "__main__":
    main()
