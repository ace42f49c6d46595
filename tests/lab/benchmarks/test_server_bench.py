"""The web app benchmark's room of visitors: its table rows and its reading of the server's log (no server run)."""

from __future__ import annotations

from lab.benchmarks import server as bench

ROOM = {
    "visitors": 30, "max_sessions": 12, "admitted": 12, "refused_503": 18, "retry_after": ["10"],
    "refusal": "busy: all 12 sessions are in use; close one or try again later", "arrival_seconds": 9.0,
    "session_create_p95_s": 2.0, "speed": 30.0, "fps_each": [6.0] * 12, "fps_min": 4.5, "fps_median": 6.0,
    "fps_total": 72.0, "health_ms": {"n": 90, "p50": 10.0, "p95": 120.0, "max": 300.0},
    "server_cpu_percent": 180.0, "log_error_lines": 0, "log_errors_first": [],
}  # fmt: skip


def test_the_room_rows_say_who_got_a_503_and_which_targets_were_met() -> None:
    r = {"room": ROOM, "targets": bench.TARGETS, "config": {"room_only": True, "seconds": 10}, "cpus": 2,
         "load_average_before": [5.0], "load_average_after": [6.0], "server": "python -m app"}  # fmt: skip
    rows = bench.room_rows(r)
    assert "12 admitted, 18 got 503 (Retry-After 10)" in rows[0][1] and rows[0][3] is True
    assert rows[1][3] is False and "4.5 frames/s" in rows[1][1]  # under the 5 frames/s target
    assert rows[2][3] is False and "p95 120.0" in rows[2][1]  # over 100 ms
    assert rows[3][3] is True
    table = bench.format_table(r)
    assert table.count("\n| room:") == 4 and "load average 5.00 before" in table


def test_log_errors_finds_tracebacks_and_error_lines_only() -> None:
    log = "INFO: started\nERROR: Exception in ASGI application\nTraceback (most recent call last):\nINFO: ok\n"
    assert bench.log_errors(log) == ["ERROR: Exception in ASGI application", "Traceback (most recent call last):"]
    assert bench.log_errors('INFO: 127.0.0.1 - "GET /api/health HTTP/1.1" 200 OK\n') == []
