"""The live web view, ``--serve [HOST:]PORT``: a page and a JSON state served by the running process.

A ``ThreadingHTTPServer`` in a daemon thread answers ``GET`` only:

    /              the page (``live_page.html``: plain HTML and JS polling the state)
    /state.json    every run's progress, robots' poses, trajectories, counts, last decisions
    /map/R/I/K.png robot I of run R, map K (``local`` or ``global``), rendered on request

Any other method gets 501 and changes nothing. When a client asks for the
state, the server raises ``wanted`` and waits up to half a second for the
driving thread's next snapshot (``node.live_state.RunFeed``); with nobody
watching, the server sleeps in ``select`` and the loops pay one flag test per step.
"""

from __future__ import annotations

import json
import re
import socket
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files

from node.live_state import (
    MAP_KINDS,
    RunSnapshot,
    map_version,
    render_robot_map,
    run_json,
)

DEFAULT_HOST = "127.0.0.1"
_MAP_PATH = re.compile(r"/map/(\d+)/(\d+)/(" + "|".join(MAP_KINDS) + r")\.png")
_ADDRESS = re.compile(r"(?:(?P<host>\[[0-9a-fA-F:.]+\]|[^:\[\]]+):)?(?P<port>\d{1,5})")


def parse_address(text: str) -> tuple[str, int]:
    """``PORT``, ``HOST:PORT`` or ``[IPv6]:PORT`` -> (host, port); the host defaults to loopback."""
    match = _ADDRESS.fullmatch(text.strip())
    if not match or int(match["port"]) > 65535:
        raise ValueError(f"--serve {text!r}: expected [HOST:]PORT, e.g. 8080 or 0.0.0.0:8080")
    host = (match["host"] or DEFAULT_HOST).strip("[]")
    return host, int(match["port"])


class LiveView:
    """The served state of the runs published to it (by ``RunFeed``), from any number of threads."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = 0, title: str = "graphslam") -> None:
        self.title = title
        #: a client waits for a fresh snapshot; read by the driving loops every step
        self.wanted = False
        self._cond = threading.Condition()
        self._runs: list[RunSnapshot] = []
        self._active = 0  # runs not finished yet
        self._version = 0
        self._progress: tuple[int, int] | None = None
        self._finished = False
        self._last_poll = -float("inf")
        self._final_served = threading.Event()
        self._pngs: dict[tuple[int, int, str], tuple[str, bytes]] = {}  # (run, robot, kind) -> (version, PNG)
        server_class = _IPv6Server if ":" in host else _Server
        try:
            self._server = server_class((host, port), _handler(self))
        except OSError as exc:
            raise OSError(f"cannot serve the live view on {host}:{port}: {exc.strerror or exc}") from None
        self._thread = threading.Thread(target=self._server.serve_forever, name="live-view", daemon=True)

    def start(self) -> LiveView:
        self._thread.start()
        return self

    @property
    def url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"

    # --- the publishing side (driving threads) ---------------------------------------
    def add_run(self, snapshot: RunSnapshot) -> int:
        with self._cond:
            self._runs.append(snapshot)
            self._active += 1
            self._version += 1
            self._cond.notify_all()
            return len(self._runs) - 1

    def publish(self, index: int, snapshot: RunSnapshot, done: bool = False) -> None:
        with self._cond:
            if done and not self._runs[index].finished:
                self._active -= 1
            self._runs[index] = snapshot
            self._version += 1
            self.wanted = False
            self._cond.notify_all()

    def set_progress(self, done: int, total: int) -> None:
        """The command's progress over all its runs (also those in worker processes)."""
        self._progress = (done, total)

    def finish(self) -> None:
        """The command is done: the page says so."""
        with self._cond:
            self._finished = True
            self._version += 1
            self._cond.notify_all()

    def close(self, linger_s: float = 5.0) -> None:
        """Stop serving; a page polling in the last few seconds first gets the final state (up to ``linger_s``)."""
        if self._finished and time.monotonic() - self._last_poll < 3.0:
            self._final_served.wait(linger_s)
        if self._thread.is_alive():
            self._server.shutdown()
        self._server.server_close()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- the serving side ----------------------------------------------------------------
    def state(self, wait_s: float = 0.5) -> dict:
        """The JSON state, after waiting up to ``wait_s`` for a snapshot newer than the last one."""
        with self._cond:
            self._last_poll = time.monotonic()
            if self._active and not self._finished:
                seen = self._version
                self.wanted = True
                self._cond.wait_for(lambda: self._version != seen, wait_s)
            runs, progress, finished = list(self._runs), self._progress, self._finished
        if progress is None:  # no overall progress given: the runs' own
            done = sum(r.total if r.finished else r.step for r in runs if r.total)
            progress = (done, sum(r.total for r in runs if r.total))
        state = {
            "title": self.title,
            "finished": finished,
            "progress": {"done": progress[0], "total": progress[1]},
            "runs": [run_json(i, run) for i, run in enumerate(runs)],
        }
        if finished:
            self._final_served.set()
        return state

    def png(self, index: int, rid: int, kind: str) -> bytes | None:
        with self._cond:
            run = self._runs[index] if index < len(self._runs) else None
        if run is None or rid >= len(run.robots):
            return None
        robot = run.robots[rid]
        version, key = map_version(robot, kind), (index, rid, kind)
        if version is None:
            return None
        cached = self._pngs.get(key)
        if cached is not None and cached[0] == version:
            return cached[1]
        png = render_robot_map(robot, kind)
        if png is not None:
            self._pngs[key] = (version, png)
        return png


class _Server(ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request, client_address) -> None:
        """A page closed mid-answer is no error worth a traceback on the run's terminal."""
        if not isinstance(sys.exc_info()[1], ConnectionError):
            super().handle_error(request, client_address)


class _IPv6Server(_Server):
    address_family = socket.AF_INET6


def _handler(view: LiveView) -> type[BaseHTTPRequestHandler]:
    page = (files("node") / "live_page.html").read_bytes()

    class Handler(BaseHTTPRequestHandler):
        server_version = "graphslam-live"

        def do_GET(self) -> None:
            path = self.path.partition("?")[0]
            if path in ("/", "/index.html"):
                self._send("text/html; charset=utf-8", page)
            elif path == "/state.json":
                self._send("application/json", json.dumps(view.state()).encode())
            elif (match := _MAP_PATH.fullmatch(path)) and (png := view.png(int(match[1]), int(match[2]), match[3])):
                self._send("image/png", png)
            else:
                self.send_error(404, "not found")

        def _send(self, content_type: str, body: bytes) -> None:
            self.send_response(200)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args) -> None:
            """Quiet: the run's own output stays readable."""

    return Handler
