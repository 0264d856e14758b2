"""The live view: a page that follows a growing run record, sweep or campaign.

`serve_monitor` starts a small HTTP server (standard library,
`http.server.ThreadingHTTPServer`) on 127.0.0.1 that serves one static page
and its drawing script, both shipped inside the package
(``reports/static/``: nothing is fetched from anywhere at run time), and a
stream of server-sent events (``/events``, the browser's ``EventSource``):

* a run record (CSV and sidecar): the new rows as the record grows, read by
  `rig.RecordFollower` (the one follower of growing records, which the
  command line's progress display also uses), with the state so far from
  `rig.StreamClassifier` and the envelope's growth rate; the page draws
  theta, phi and the drive against time and the envelope on a log scale;
* a sweep store (Zarr): the grid's final states as points are finished,
  over the theory's edges at the store's parameters (`figures.theory_curves`);
* a campaign (a store with its ``<store>.runs/`` folder of run records): the
  phase diagram filling point by point and the run under way, followed.

The server only reads files that the run appends to: it never touches the
real-time loop's memory or process, so it cannot change the loop's timing
beyond the CPU it takes (``run --live`` starts it as a separate process at
a lower scheduling priority). Each event is one JSON object; the stream ends
with an ``end`` event after the record closes or the sweep completes, and
the page then closes its connection.

Events
------
Each event's data is one JSON object:

* ``meta``: kind ("record", "sweep" or "campaign"), target, colours;
* ``record``: path and sidecar metadata (a record starts, or a campaign
  moves on to its next run);
* ``rows``: lists t_s, theta_rad, phi_rad, drive_rad, lateness_s (null for NaN);
* ``status``: rows, t_s, state, growth_per_s, growth_se_per_s,
  amplitude_rad, lateness_p99_s, closed and, once closed, stopped,
  final_state, timing;
* ``grid``: wbar, abar, state codes (-1 not computed), done, points;
* ``theory``: continuous and sampled curves {"wbar", "abar"}, label;
* ``end``: why the stream ends.
"""

from __future__ import annotations

import ipaddress
import json
import threading
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path

from .monitor_events import RecordStream, StoreStream, event, finished, theory_event

__all__ = [
    "LiveView",
    "MonitorRequest",
    "MonitorServer",
    "MonitorTarget",
    "resolve_target",
    "serve_monitor",
    "LOCAL_HOST",
]

#: The only address served on unless another is asked for explicitly.
LOCAL_HOST = "127.0.0.1"

_STATIC = {
    "/": ("monitor.html", "text/html; charset=utf-8"),
    "/index.html": ("monitor.html", "text/html; charset=utf-8"),
    "/monitor.js": ("monitor.js", "text/javascript; charset=utf-8"),
}


@dataclass(frozen=True)
class MonitorTarget:
    """What the live view follows.

    Attributes
    ----------
    kind : {"record", "sweep", "campaign"}
    path : Path
        The record's CSV, or the sweep's store.
    runs : Path or None
        A campaign's folder of run records.
    """

    kind: str
    path: Path
    runs: Path | None = None

    def to_dict(self) -> dict:
        """Plain dict."""
        return {
            "kind": self.kind,
            "path": str(self.path),
            "runs": None if self.runs is None else str(self.runs),
        }


def resolve_target(target=None, folder="runs") -> MonitorTarget:
    """The record, sweep or campaign a path names.

    Parameters
    ----------
    target : str or Path or None
        A run record (``.csv``, which need not exist yet: the view waits for
        it), a sweep store (a folder ending in ``.zarr``, or any Zarr
        folder), or a campaign's store (a store beside a ``<store>.runs/``
        folder). None: the newest record under ``folder``.
    folder : str or Path
        Where to look for the newest record when ``target`` is None.

    Returns
    -------
    MonitorTarget

    Raises
    ------
    ValueError
        The path is none of these (the message says what is accepted).
    """
    if target is None:
        recs = sorted(Path(folder).glob("*.csv"), key=lambda p: p.stat().st_mtime)
        if not recs:
            raise ValueError(
                f"monitor: no run record under {folder}/; give a RECORD (.csv), a SWEEP or "
                "a CAMPAIGN store (.zarr)"
            )
        return MonitorTarget("record", recs[-1])
    p = Path(target)
    if p.suffix.lower() == ".csv":
        if p.exists() and not p.is_file():
            raise ValueError(f"monitor: {p}: is not a file; expected a run record (.csv)")
        return MonitorTarget("record", p)
    runs = p.with_name(p.name + ".runs")
    is_store = p.is_dir() and (
        (p / ".zgroup").exists() or (p / "zarr.json").exists() or p.suffix.lower() == ".zarr"
    )
    if is_store:
        return MonitorTarget(
            "campaign" if runs.is_dir() else "sweep", p, runs if runs.is_dir() else None
        )
    if not p.exists() and p.suffix.lower() == ".zarr":
        raise ValueError(f"monitor: {p}: no such store (a sweep store is followed once it exists)")
    raise ValueError(
        f"monitor: {p}: expected a run record (.csv), a sweep store or a campaign store (.zarr)"
    )


@dataclass(frozen=True)
class MonitorRequest:
    """How to serve the live view.

    Attributes
    ----------
    target : MonitorTarget
    host : str
        Address to listen on; `LOCAL_HOST` unless ``host_explicit``.
    port : int
        TCP port, 0 for any free one.
    host_explicit : bool
        True when the host was asked for (``--host``); any other address than
        `LOCAL_HOST` is refused without it.
    poll_s : float
        Interval between reads of the files [s].
    """

    target: MonitorTarget
    host: str = LOCAL_HOST
    port: int = 0
    host_explicit: bool = False
    poll_s: float = 0.2

    def __post_init__(self):
        if (
            isinstance(self.port, bool)
            or not isinstance(self.port, int)
            or not (0 <= self.port <= 65535)
        ):
            raise ValueError(f"http-port: expected a whole number 0..65535, found {self.port!r}")
        if not (isinstance(self.poll_s, int | float) and 0.01 <= self.poll_s <= 10):
            raise ValueError(
                f"poll: expected a number of seconds in 0.01..10, found {self.poll_s!r}"
            )
        try:
            ipaddress.ip_address(self.host)
        except ValueError:
            if self.host != "localhost":
                raise ValueError(
                    f"host: expected an IP address (e.g. 127.0.0.1), found {self.host!r}"
                ) from None
        if not self.host_explicit and self.host != LOCAL_HOST:
            raise ValueError(
                f"host: the live view serves on {LOCAL_HOST} only; {self.host!r} needs --host"
            )

    @property
    def local(self) -> bool:
        """True when only this machine can reach the server."""
        if self.host == "localhost":
            return True
        return ipaddress.ip_address(self.host).is_loopback


class MonitorServer:
    """The live view's HTTP server (see the module's description).

    Parameters
    ----------
    request : MonitorRequest

    Attributes
    ----------
    url : str
        The page's address.
    """

    def __init__(self, request: MonitorRequest):
        self.request = request
        self._stop = threading.Event()
        self._theory = None
        self._theory_lock = threading.Lock()
        try:
            self.httpd = ThreadingHTTPServer((request.host, request.port), self._handler())
        except OSError as exc:
            raise OSError(
                f"http-port {request.port}: cannot listen on {request.host} ({exc.strerror}); "
                "choose another port, or 0 for a free one"
            ) from exc
        self.httpd.daemon_threads = True
        host, port = self.httpd.server_address[:2]
        self.port = int(port)
        shown = f"[{host}]" if ":" in host else host
        self.url = f"http://{shown}:{self.port}/"

    # -- the theory once per server (a store's parameters do not change) -------------
    def theory_for(self, attrs, w, a):
        with self._theory_lock:
            if self._theory is None:
                self._theory = theory_event(attrs, w, a) or {}
            return self._theory or None

    def warm_up(self) -> None:
        """Compile the streaming classifier now, not while the run is under way."""
        from rig import ClassifierConfig, StreamClassifier

        c = StreamClassifier(ClassifierConfig())
        c.update(0.0, 0.0)
        c.result()

    def _streams(self):
        t = self.request.target
        if t.kind == "record":
            return RecordStream(t.path)
        return StoreStream(t, self.theory_for)

    def _allowed_host(self, header: str | None) -> bool:
        """The Host header names this server (a page of another site cannot read it)."""
        if not self.request.local:
            return True
        if not header:
            return False
        name = header.rsplit(":", 1)[0] if not header.startswith("[") else header
        return name in ("127.0.0.1", "localhost", "[::1]")

    def _handler(self):
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args):  # quiet: the terminal belongs to the run
                pass

            def do_GET(self):
                if not server._allowed_host(self.headers.get("Host")):
                    self.send_error(403, "this live view answers requests for 127.0.0.1 only")
                    return
                path = self.path.split("?", 1)[0]
                if path in _STATIC:
                    name, ctype = _STATIC[path]
                    body = resources.files("reports").joinpath("static", name).read_bytes()
                    self.send_response(200)
                    self.send_header("Content-Type", ctype)
                    self.send_header("Content-Length", str(len(body)))
                    self.send_header("Cache-Control", "no-store")
                    self.end_headers()
                    self.wfile.write(body)
                elif path == "/events":
                    self._events()
                else:
                    self.send_error(404, "not found: the live view serves /, /monitor.js, /events")

            def _events(self):
                self.send_response(200)
                self.send_header("Content-Type", "text/event-stream")
                self.send_header("Cache-Control", "no-store")
                self.send_header("Connection", "close")
                self.end_headers()
                self.close_connection = True
                from .figures import COLORS, STATE_COLORS

                req = server.request
                meta = {
                    **req.target.to_dict(),
                    "target": str(req.target.path),
                    "colors": COLORS,
                    "state_colors": STATE_COLORS,
                    "state_codes": {"dual": 0, "mixed": 1, "undetermined": 2, "runaway": 3},
                }
                stream = server._streams()
                try:
                    self.wfile.write(event("meta", meta))
                    self.wfile.flush()
                    quiet = 0.0
                    while not server._stop.is_set():
                        evs = stream.events()
                        if evs:
                            self.wfile.write(b"".join(evs))
                            self.wfile.flush()
                            quiet = 0.0
                        else:
                            quiet += req.poll_s
                            if quiet >= 15.0:  # a comment keeps proxies and the browser patient
                                self.wfile.write(b": waiting\n\n")
                                self.wfile.flush()
                                quiet = 0.0
                        why = finished(stream)
                        if why:
                            self.wfile.write(event("end", {"why": why}))
                            self.wfile.flush()
                            return
                        server._stop.wait(req.poll_s)
                    self.wfile.write(event("end", {"why": "the live view stopped"}))
                    self.wfile.flush()
                except (BrokenPipeError, ConnectionResetError):
                    return  # the page was closed

        return Handler

    def serve_forever(self) -> None:
        """Serve until `shutdown` (or Ctrl-C in the calling thread)."""
        self.httpd.serve_forever(poll_interval=0.2)

    def shutdown(self) -> None:
        """End every stream with an ``end`` event and stop serving."""
        self._stop.set()
        self.httpd.shutdown()
        self.httpd.server_close()

    def start(self) -> MonitorServer:
        """Serve from a background thread (for use inside a Python session)."""
        threading.Thread(target=self.serve_forever, daemon=True).start()
        return self


def serve_monitor(request: MonitorRequest, *, ready=None) -> None:
    """Serve the live view until interrupted.

    Parameters
    ----------
    request : MonitorRequest
    ready : callable, optional
        ``ready(server)`` once listening (the command line prints the address).
    """
    server = MonitorServer(request)
    server.warm_up()
    if ready is not None:
        ready(server)
    try:
        server.serve_forever()
    finally:
        server._stop.set()
        server.httpd.server_close()


class LiveView:
    """A monitor in a process of its own beside a run (``run --live``).

    The monitor process runs ``interreality monitor TARGET --json`` at a lower
    scheduling priority (nice 10) and in a session of its own (Ctrl-C at the
    terminal reaches the run, which closes its record; the view then ends
    its stream and is stopped by `stop`).

    Parameters
    ----------
    target : str or Path
        The record (or store) the run is about to write.
    port : int
        TCP port, 0 for any free one.
    poll_s : float
        Interval between reads of the files [s].
    timeout_s : float
        Longest wait for the monitor to listen [s].

    Attributes
    ----------
    url : str
        The page's address.
    """

    def __init__(self, target, port: int = 0, poll_s: float = 0.2, timeout_s: float = 60.0):
        import os
        import subprocess
        import sys

        MonitorRequest(MonitorTarget("record", Path(target)), port=port, poll_s=poll_s)
        self.poll_s = poll_s
        argv = [
            sys.executable,
            "-m",
            "reports.cli",
            "monitor",
            str(target),
            "--http-port",
            str(port),
            "--poll",
            repr(poll_s),
            "--json",
            "-q",
        ]
        from rig import parent_env

        self.process = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            env=parent_env(),  # it ends when the run's process does, even killed (rig.parent)
            start_new_session=True,
            preexec_fn=lambda: os.nice(10),
            text=True,
        )
        line = self._first_line(timeout_s)
        try:
            self.info = json.loads(line)
        except ValueError:
            err = self.process.stderr.read() if self.process.poll() is not None else ""
            self.stop()
            msg = " ".join(err.split()) or "it printed no address"
            raise RuntimeError(f"live view: the monitor did not start: {msg}") from None
        self.url = self.info["url"]

    def _first_line(self, timeout_s: float) -> str:
        box = []
        t = threading.Thread(target=lambda: box.append(self.process.stdout.readline()), daemon=True)
        t.start()
        t.join(timeout_s)
        return box[0] if box else ""

    def stop(self, grace_s: float | None = None) -> None:
        """Let the view send its last events, then stop the monitor process.

        Parameters
        ----------
        grace_s : float, optional
            Wait before stopping [s] (default: three polls and half a second,
            time for the view to see the closed record and end its stream).
        """
        import signal
        import subprocess

        p = self.process
        if p.poll() is None:
            try:
                p.wait(timeout=3 * self.poll_s + 0.5 if grace_s is None else grace_s)
            except subprocess.TimeoutExpired:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        for f in (p.stdout, p.stderr):
            if f is not None:
                f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False
