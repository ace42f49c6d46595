"""``python -m app.bench [--json] [--seconds S]``: the web app's performance targets.

Everything is measured against a real server: ``python -m app`` started in a subprocess on a
free localhost port, with the session limit and the top speed raised for the benchmark.

* **Question to first top-5 answer**: ``POST /api/sessions/{id}/answer`` round trips on a session
  playing at real-time speed (30 steps/s), and the page's own path, a question sent over the
  session's WebSocket until the first update that answers it arrives.  p50 / p95 / max in ms
  (target: p95 at most 50 ms).
* **Streaming**: egocentric frames per second received by one WebSocket client whose session
  plays at top speed (target: at least 30), then by each of 8 clients at once, each with a
  session of its own as 8 browser tabs would have, once at real-time speed and once at top
  speed (target: at least 15 each).  The server process's CPU use over each window is reported
  in percent of one core (psutil if installed, else ``/proc/<pid>/stat``).

* **A room full of visitors** (``--clients N``, e.g. 30): N visitors arrive at once, each as the page does
  (``POST /api/sessions``, play at real-time speed, a stream ticket, the stream WebSocket).  Past the server's
  session limit (``--max-sessions``) a visitor gets 503 with ``Retry-After``: counted, with the reply's message.
  Within it: each admitted visitor's frames/s, ``GET /api/health`` latency (p50 / p95, polled meanwhile) and
  the lines of the server's log that name an error.  ``--room-only`` measures this alone.

The clients run in this process, on the same cores as the server, as a browser on the same
machine would.  Each window lasts ``--seconds`` after a one-second warm-up.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from env.cli import config_arguments, parse_config

EGO_TAG = 1  # first byte of an egocentric frame message (app/routes/stream.py)
TARGETS = {
    "answer_p95_ms": 50.0,
    "one_client_fps": 30.0,
    "per_client_fps": 15.0,
    "room_fps": 5.0,
    "health_p95_ms": 100.0,
}


@dataclass(frozen=True)
class BenchConfig:
    """What to measure and for how long."""

    seconds: float = 20.0
    """Length of each measurement window (after a one-second warm-up)."""
    clients: int = 8
    """Stream clients at once in the many-clients measurements, each with a session of its own."""
    top_speed: float = 1000.0
    """Steps per second asked for "top speed" (the server's ``--max-steps-per-second`` is set to it)."""
    realtime_speed: float = 30.0
    """Steps per second of real-time play."""
    max_sessions: int = 0
    """The server's session limit (``--max-sessions``); 0: ``clients + 2``, so every client is admitted."""
    room_only: bool = False
    """Measure only the room of ``clients`` visitors (arrival, 503s past the limit, frames/s, health latency)."""
    max_answer_requests: int = 2000
    """At most this many answer requests per latency measurement (it also stops after ``seconds``)."""
    startup_timeout: float = 120.0
    """Seconds to wait for the server to answer ``/api/health``."""

    def __post_init__(self) -> None:
        if self.seconds <= 0 or self.clients < 1 or self.max_answer_requests < 1 or self.max_sessions < 0:
            raise ValueError("seconds must be > 0, clients and max_answer_requests >= 1, max_sessions >= 0")
        if not 0 < self.realtime_speed <= self.top_speed:
            raise ValueError("need 0 < realtime_speed <= top_speed")


# ----------------------------------------------------------------------------- the server
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process so far (all its threads)."""
    try:
        import psutil

        t = psutil.Process(pid).cpu_times()
        return t.user + t.system
    except ImportError:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


class Server:
    """``python -m app`` in a subprocess, its base URL, and its CPU use."""

    def __init__(self, cfg: BenchConfig, workdir: Path) -> None:
        self.port = _free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.log_path = workdir / "server.log"
        self.args = [
            sys.executable, "-m", "app", "--host", "127.0.0.1", "--port", str(self.port), "--seed", "0",
            "--max-sessions", str(cfg.max_sessions or cfg.clients + 2), "--max-steps-per-second", str(cfg.top_speed),
            "--compare", "lstm",  # no extra agents to load: the benchmark runs the main one
            "--viser-port", "0", "--rerun-grpc-port", "0", "--recordings-dir", str(workdir / "recordings"),
        ]  # fmt: skip
        self._log = self.log_path.open("wb")
        self.proc = subprocess.Popen(self.args, stdout=self._log, stderr=subprocess.STDOUT)
        self._wait_ready(cfg.startup_timeout)

    def _wait_ready(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the server exited with {self.proc.returncode}:\n{self.log_tail()}")
            try:
                if httpx.get(f"{self.base}/api/health", timeout=2).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        tail = self.log_tail()  # before stop(), which closes the log
        self.stop()
        raise RuntimeError(f"the server did not answer within {timeout:.0f} s:\n{tail}")

    def log_tail(self, chars: int = 3000) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")[-chars:]

    def cpu_seconds(self) -> float:
        return _cpu_seconds(self.proc.pid)

    def stop(self) -> None:
        """Interrupt the server (a graceful shutdown), kill it if it does not end."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


@contextmanager
def running_server(cfg: BenchConfig) -> Iterator[Server]:
    with tempfile.TemporaryDirectory(prefix="app-bench-") as tmp:
        server = Server(cfg, Path(tmp))
        try:
            yield server
        finally:
            server.stop()


# ----------------------------------------------------------------------------- measurements
def _summary_ms(samples: list[float]) -> dict[str, float]:
    ms = np.asarray(samples) * 1000.0
    return {
        "n": int(ms.size),
        "p50": float(np.percentile(ms, 50)),
        "p95": float(np.percentile(ms, 95)),
        "max": float(ms.max()),
    }


def _questions(http: httpx.Client) -> list[str]:
    examples = http.get("/api/vocabulary").json()["examples"]
    return [q for level in examples.values() for q in level]


_TOKENS: dict[str, str] = {}  # session id -> the token every request about it carries (app.deps)


def _auth(sid: str) -> dict[str, str]:
    return {"X-Session-Token": _TOKENS[sid]}


def _stream_url(base: str, sid: str) -> str:
    """The stream's URL; a script sends the token as a header on the handshake (:func:`_connect`)."""
    return base.replace("http://", "ws://") + f"/api/sessions/{sid}/stream"


def _connect(url: str, sid: str | None = None):
    """A WebSocket connection with the session's token in its header (no token in the URL, ``sid`` None: none)."""
    from websockets.asyncio.client import connect

    return connect(url, max_size=2**22, additional_headers=_auth(sid) if sid else None)


def _new_session(http: httpx.Client, speed: float, seed: int = 0) -> str:
    r = http.post("/api/sessions", json={"seed": seed})
    r.raise_for_status()
    sid = r.json()["id"]
    _TOKENS[sid] = r.json()["token"]
    control = {"action": "play", "speed": speed}
    http.post(f"/api/sessions/{sid}/control", json=control, headers=_auth(sid)).raise_for_status()
    return sid


def measure_http_latency(http: httpx.Client, sid: str, questions: list[str], cfg: BenchConfig) -> dict[str, Any]:
    """Round trips of ``POST /api/sessions/{sid}/answer``, the session playing meanwhile."""
    samples: list[float] = []
    deadline = time.monotonic() + cfg.seconds
    while time.monotonic() < deadline and len(samples) < cfg.max_answer_requests:
        question = questions[len(samples) % len(questions)]
        t0 = time.perf_counter()
        r = http.post(f"/api/sessions/{sid}/answer", json={"question": question}, headers=_auth(sid))
        samples.append(time.perf_counter() - t0)
        if r.status_code != 200 or len(r.json()["answers"]) != 5:
            raise RuntimeError(f"answer request failed: {r.status_code} {r.text[:200]}")
    return _summary_ms(samples)


async def _ws_latency(url: str, sid: str, questions: list[str], cfg: BenchConfig) -> dict[str, Any]:
    samples: list[float] = []
    async with _connect(url, sid) as ws:
        deadline = time.monotonic() + cfg.seconds
        i = 0
        while time.monotonic() < deadline and len(samples) < cfg.max_answer_requests:
            question = questions[i % len(questions)]
            i += 1
            t0 = time.perf_counter()
            await ws.send(json.dumps({"question": question}))
            while True:
                message = await asyncio.wait_for(ws.recv(), timeout=10)
                if isinstance(message, str):
                    update = json.loads(message)
                    if update.get("question") == question and update.get("answers"):
                        break
            samples.append(time.perf_counter() - t0)
    return _summary_ms(samples)


async def _count_frames(
    base: str, sid: str, stop_at: float, start_at: float, http: httpx.AsyncClient
) -> tuple[int, int]:
    """(egocentric frames received between ``start_at`` and ``stop_at``, episodes restarted) for one client.

    A finished episode is restarted at once (``restart``: the same room again), as a looping demo would,
    so the window holds whole episodes and the resets between them.
    """
    frames, restarted, last_done_episode = 0, 0, -1
    async with _connect(_stream_url(base, sid), sid) as ws:
        while (now := time.monotonic()) < stop_at:
            try:
                message = await asyncio.wait_for(ws.recv(), timeout=max(0.01, stop_at - now))
            except TimeoutError:
                break
            if isinstance(message, bytes):
                frames += message[:1] == bytes([EGO_TAG]) and time.monotonic() >= start_at
                continue
            update = json.loads(message)
            if update["done"] and update["episode"] != last_done_episode:
                last_done_episode = update["episode"]
                restarted += 1
                await http.post(f"/api/sessions/{sid}/control", json={"action": "restart"}, headers=_auth(sid))
    return frames, restarted


def measure_streaming(server: Server, http: httpx.Client, clients: int, speed: float, cfg: BenchConfig) -> dict:
    """Frames per second to each of ``clients`` WebSocket clients (a session each, playing at ``speed``)."""
    sids = [_new_session(http, speed, seed=i) for i in range(clients)]

    async def run() -> tuple[list[tuple[int, int]], float, float]:
        async with httpx.AsyncClient(base_url=server.base, timeout=30) as control:
            start_at = time.monotonic() + 1.0  # warm-up: connections open, first frames
            stop_at = start_at + cfg.seconds
            tasks = [asyncio.create_task(_count_frames(server.base, s, stop_at, start_at, control)) for s in sids]
            await asyncio.sleep(max(0.0, start_at - time.monotonic()))
            cpu0, t0 = server.cpu_seconds(), time.monotonic()
            await asyncio.sleep(max(0.0, stop_at - time.monotonic()))
            cpu1, t1 = server.cpu_seconds(), time.monotonic()
            results = await asyncio.gather(*tasks)
        return list(results), 100.0 * (cpu1 - cpu0) / (t1 - t0), t1 - t0

    results, cpu, elapsed = asyncio.run(run())
    fps = [frames / cfg.seconds for frames, _ in results]
    for sid in sids:  # sessions outlive their streams: free them
        http.delete(f"/api/sessions/{sid}", headers=_auth(sid))
    return {
        "clients": clients,
        "speed": speed,
        "fps_each": [round(f, 1) for f in fps],
        "fps_min": min(fps),
        "fps_median": statistics.median(fps),
        "fps_total": sum(fps),
        "server_cpu_percent": cpu,
        "episodes_restarted": sum(r for _, r in results),
        "window_seconds": round(elapsed, 2),
    }


async def _visitor_frames(base: str, url: str, stop_at: float, start_at: float) -> int:
    """Egocentric frames one admitted visitor receives in the window, over a ticketed stream (as the page)."""
    frames = 0
    async with _connect(url) as ws:
        while (now := time.monotonic()) < stop_at:
            try:
                message = await asyncio.wait_for(ws.recv(), timeout=max(0.01, stop_at - now))
            except TimeoutError:
                break
            frames += isinstance(message, bytes) and message[:1] == bytes([EGO_TAG]) and time.monotonic() >= start_at
    return frames


async def _arrive(http: httpx.AsyncClient, seed: int, speed: float) -> dict[str, Any]:
    """One visitor's arrival as the page makes it: a session (or the 503 past the limit), play, a stream ticket."""
    t0 = time.perf_counter()
    r = await http.post("/api/sessions", json={"seed": seed})
    if r.status_code == 503:
        return {"admitted": False, "retry_after": r.headers.get("retry-after"), "detail": r.json()["detail"]}
    r.raise_for_status()
    sid, token = r.json()["id"], r.json()["token"]
    _TOKENS[sid] = token
    created = time.perf_counter() - t0
    (
        await http.post(f"/api/sessions/{sid}/control", json={"action": "play", "speed": speed}, headers=_auth(sid))
    ).raise_for_status()
    ticket = (await http.post(f"/api/sessions/{sid}/ticket", headers=_auth(sid))).json()["ticket"]
    return {"admitted": True, "sid": sid, "ticket": ticket, "created_s": created}


async def _poll_health(http: httpx.AsyncClient, stop_at: float, start_at: float) -> list[float]:
    samples = []
    while time.monotonic() < stop_at:
        t0 = time.perf_counter()
        r = await http.get("/api/health")
        if time.monotonic() >= start_at:
            samples.append(time.perf_counter() - t0)
        r.raise_for_status()
        await asyncio.sleep(0.1)
    return samples


ERROR_WORDS = ("ERROR", "Traceback", "Exception")


def log_errors(text: str) -> list[str]:
    """The server log's lines that name an error (uvicorn's ERROR level, a traceback, an exception)."""
    return [line for line in text.splitlines() if any(w in line for w in ERROR_WORDS)]


def measure_room(server: Server, cfg: BenchConfig) -> dict[str, Any]:
    """``cfg.clients`` visitors at once at real-time speed: who is admitted, their frames/s, /api/health latency."""

    async def run() -> dict[str, Any]:
        limits = httpx.Limits(max_connections=cfg.clients + 4)
        async with httpx.AsyncClient(base_url=server.base, timeout=120, limits=limits) as http:
            t0 = time.perf_counter()
            arrivals = await asyncio.gather(*(_arrive(http, i, cfg.realtime_speed) for i in range(cfg.clients)))
            arrival_s = time.perf_counter() - t0
            admitted = [a for a in arrivals if a["admitted"]]
            start_at = time.monotonic() + 1.0
            stop_at = start_at + cfg.seconds
            ws_base = server.base.replace("http://", "ws://")
            streams = [
                asyncio.create_task(
                    _visitor_frames(server.base, f"{ws_base}/api/sessions/{a['sid']}/stream?ticket={a['ticket']}",
                                    stop_at, start_at)
                )
                for a in admitted
            ]  # fmt: skip
            health = asyncio.create_task(_poll_health(http, stop_at, start_at))
            await asyncio.sleep(max(0.0, start_at - time.monotonic()))
            cpu0, w0 = server.cpu_seconds(), time.monotonic()
            frames = await asyncio.gather(*streams)
            cpu1, w1 = server.cpu_seconds(), time.monotonic()
            latency = await health
            for a in admitted:
                await http.delete(f"/api/sessions/{a['sid']}", headers=_auth(a["sid"]))
        fps = [f / cfg.seconds for f in frames]
        refused = [a for a in arrivals if not a["admitted"]]
        return {
            "visitors": cfg.clients,
            "max_sessions": cfg.max_sessions or cfg.clients + 2,
            "admitted": len(admitted),
            "refused_503": len(refused),
            "retry_after": sorted({a["retry_after"] for a in refused}),
            "refusal": refused[0]["detail"] if refused else None,
            "arrival_seconds": round(arrival_s, 2),
            "session_create_p95_s": float(np.percentile([a["created_s"] for a in admitted], 95)) if admitted else None,
            "speed": cfg.realtime_speed,
            "fps_each": [round(f, 1) for f in fps],
            "fps_min": min(fps) if fps else 0.0,
            "fps_median": statistics.median(fps) if fps else 0.0,
            "fps_total": sum(fps),
            "health_ms": _summary_ms(latency),
            "server_cpu_percent": 100.0 * (cpu1 - cpu0) / (w1 - w0),
        }

    result = asyncio.run(run())
    errors = log_errors(server.log_tail(10_000_000))
    return {**result, "log_error_lines": len(errors), "log_errors_first": errors[:5]}


def run(cfg: BenchConfig) -> dict[str, Any]:
    """Start a server, run every measurement, stop the server; the figures as a JSON-ready dict."""
    load_before = os.getloadavg()
    if cfg.room_only:
        with running_server(cfg) as server:
            room = measure_room(server, cfg)
            server_args = server.args[1:]
        return {
            "config": asdict(cfg), "server": " ".join(["python", *server_args]), "cpus": os.cpu_count(),
            "load_average_before": [round(x, 2) for x in load_before],
            "load_average_after": [round(x, 2) for x in os.getloadavg()], "room": room, "targets": TARGETS,
        }  # fmt: skip
    with running_server(cfg) as server, httpx.Client(base_url=server.base, timeout=30) as http:
        questions = _questions(http)
        sid = _new_session(http, cfg.realtime_speed)
        http_latency = measure_http_latency(http, sid, questions, cfg)
        ws_latency = asyncio.run(_ws_latency(_stream_url(server.base, sid), sid, questions, cfg))
        http.delete(f"/api/sessions/{sid}", headers=_auth(sid))
        one = measure_streaming(server, http, 1, cfg.top_speed, cfg)
        many_realtime = measure_streaming(server, http, cfg.clients, cfg.realtime_speed, cfg)
        many_top = measure_streaming(server, http, cfg.clients, cfg.top_speed, cfg)
        room = measure_room(server, cfg)
        server_args = server.args[1:]
    return {
        "config": asdict(cfg),
        "server": " ".join(["python", *server_args]),
        "cpus": os.cpu_count(),
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
        "answer_latency_http_ms": http_latency,
        "answer_latency_ws_ms": ws_latency,
        "stream_one_client_top_speed": one,
        "stream_many_clients_realtime": many_realtime,
        "stream_many_clients_top_speed": many_top,
        "room": room,
        "targets": TARGETS,
    }


def room_rows(r: dict[str, Any]) -> list[tuple[str, str, str, bool | None, str]]:
    """The room-of-visitors rows of the table."""
    room, t = r["room"], r["targets"]
    health = room["health_ms"]
    return [
        (
            f"room: {room['visitors']} visitors arrive, limit {room['max_sessions']}",
            f"{room['admitted']} admitted, {room['refused_503']} got 503 (Retry-After {', '.join(room['retry_after'])})"
            if room["refused_503"] else f"{room['admitted']} admitted",
            "503 past the limit", room["admitted"] <= room["max_sessions"], "",
        ),
        (
            f"room: stream per admitted visitor, {room['speed']:g} steps/s",
            f"{room['fps_min']:.1f} frames/s (min; median {room['fps_median']:.1f}, total {room['fps_total']:.0f})",
            f">= {t['room_fps']:.0f}", room["fps_min"] >= t["room_fps"], f"{room['server_cpu_percent']:.0f}%",
        ),
        (
            f"room: GET /api/health (n={health['n']})",
            f"p50 {health['p50']:.1f} / p95 {health['p95']:.1f} / max {health['max']:.1f} ms",
            f"p95 < {t['health_p95_ms']:.0f} ms", health["p95"] < t["health_p95_ms"], "",
        ),
        ("room: error lines in the server log", str(room["log_error_lines"]), "0", room["log_error_lines"] == 0, ""),
    ]  # fmt: skip


def format_table(r: dict[str, Any]) -> str:
    """The figures as a Markdown table (the README's format)."""
    t = r["targets"]
    rows = []
    if r["config"].get("room_only"):
        return _table(r, room_rows(r))
    for key, label in (("answer_latency_http_ms", "POST /answer"), ("answer_latency_ws_ms", "WebSocket question")):
        s = r[key]
        value = f"p50 {s['p50']:.1f} / p95 {s['p95']:.1f} / max {s['max']:.1f} ms"
        met = s["p95"] <= t["answer_p95_ms"]
        rows.append((f"question to top 5, {label} (n={s['n']})", value, f"p95 <= {t['answer_p95_ms']:.0f} ms", met, ""))
    for key, label, target in (
        ("stream_one_client_top_speed", "1 client, top speed", t["one_client_fps"]),
        (
            "stream_many_clients_realtime",
            f"{r['config']['clients']} clients, {r['config']['realtime_speed']:g} steps/s each",
            t["per_client_fps"],
        ),
        ("stream_many_clients_top_speed", f"{r['config']['clients']} clients, top speed", t["per_client_fps"]),
    ):
        s = r[key]
        value = f"{s['fps_min']:.1f} frames/s" + (
            f" (min per client; median {s['fps_median']:.1f}, total {s['fps_total']:.0f})" if s["clients"] > 1 else ""
        )
        rows.append(
            (f"stream, {label}", value, f">= {target:.0f}", s["fps_min"] >= target, f"{s['server_cpu_percent']:.0f}%")
        )
    return _table(r, rows + (room_rows(r) if "room" in r else []))


def _table(r: dict[str, Any], rows: list) -> str:
    lines = ["| measurement | value | target | met | server CPU (% of a core) |", "|---|---|---|---|---:|"]
    lines += [f"| {m} | {v} | {tg} | {'yes' if ok else 'no'} | {cpu} |" for m, v, tg, ok, cpu in rows]
    lines.append(
        f"\n{r['cpus']} CPUs; load average {r['load_average_before'][0]:.2f} before, {r['load_average_after'][0]:.2f}"
        f" after; windows of {r['config']['seconds']:g} s; server: {r['server']}"
    )
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line, its config in ``config``."""
    p = argparse.ArgumentParser(prog="python -m app.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument("--from-json", type=Path, default=None, help="print the table of a saved --json run")
    config_arguments(p, BenchConfig, title="the measurements")
    config, a = parse_config(p, BenchConfig(), argv)
    a.config = config
    return a


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m app.bench [--seconds S] [--json]``: start a server, measure it, print the figures."""
    a = parse_args(argv)
    result = json.loads(a.from_json.read_text()) if a.from_json else run(a.config)
    print(json.dumps(result, indent=2) if a.json else format_table(result))


if __name__ == "__main__":
    main()
