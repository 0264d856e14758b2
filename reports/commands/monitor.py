"""interreality monitor: a live view in the browser of a run, sweep or campaign under way."""

from __future__ import annotations

import sys

from .._common import UsageError, dump_json

HELP = "live view in the browser of a growing record, sweep or campaign"

DESCRIPTION = """\
Serve a page that follows a run record, a sweep store or a campaign as the
files grow: theta, phi and the drive against time with the state so far and
the envelope's growth for a record; the phase diagram filling point by
point over the theory's edges for a sweep or a campaign (and the campaign's
run under way). The page and its drawing script are part of the package:
nothing is fetched from the internet. The view only reads the files the run
appends to, through the same record follower as the progress display, and
cannot change the loop's timing.

The server listens on 127.0.0.1 only, so that only this machine can see
it; another address is refused unless given with --host (then anyone who
reaches that address sees the page: it says so on stderr). The address is
printed on stdout (with --json, as one JSON object) once it listens; stop
it with Ctrl-C. To watch a run from its start, give it --live:
interreality run --realtime --live starts this view beside the run and
prints its address."""

EXAMPLES = """\
examples:
  interreality monitor runs/20260101-120000-run.csv
  interreality monitor sweeps/tongue.zarr --http-port 8765
  interreality monitor --http-port 8765
"""


def add_parser(p) -> None:
    """Flags of the subcommand."""
    p.add_argument(
        "target",
        nargs="?",
        metavar="RECORD | SWEEP | CAMPAIGN",
        help="a run record (.csv; it need not exist yet), a sweep store or a campaign "
        "store (.zarr); default: the newest record under runs/",
    )
    p.add_argument(
        "--http-port",
        default="0",
        metavar="P",
        help="TCP port to listen on, 0 for any free one (default: 0)",
    )
    p.add_argument(
        "--host",
        default=None,
        metavar="ADDR",
        help="listen on ADDR instead of 127.0.0.1, for other machines to see the page "
        "(default: 127.0.0.1 only)",
    )
    p.add_argument(
        "--poll",
        default="0.2",
        metavar="S",
        help="interval between reads of the files [s] (default: 0.2)",
    )
    p.add_argument("--json", action="store_true", help="print the address as one JSON object")


def _port(text: str) -> int:
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise UsageError(f"--http-port: expected a whole number 0..65535, found {text!r}") from None
    if not 0 <= v <= 65535:
        raise UsageError(f"--http-port: expected a whole number 0..65535, found {text!r}")
    return v


def run(args) -> int:
    """Parse, serve until interrupted."""
    from .._common import parse_number
    from ..monitor import LOCAL_HOST, MonitorRequest, resolve_target, serve_monitor

    port = _port(args.http_port)
    poll = parse_number("poll", args.poll)
    try:
        target = resolve_target(args.target)
        req = MonitorRequest(
            target,
            host=args.host or LOCAL_HOST,
            port=port,
            host_explicit=args.host is not None,
            poll_s=poll,
        )
    except ValueError as exc:
        text = str(exc)
        raise UsageError(
            f"--{text}" if text.startswith(("host", "poll", "http")) else text
        ) from None

    def ready(server):
        if not req.local:
            print(
                f"interreality: monitor: listening on {req.host} (--host): any machine that "
                "reaches this address can see the page",
                file=sys.stderr,
            )
        if args.json:
            dump_json(
                {
                    "url": server.url,
                    "host": req.host,
                    "port": server.port,
                    "target": target.to_dict(),
                }
            )
        else:
            print(server.url)
        sys.stdout.flush()
        if not args.quiet:
            print(
                f"interreality: monitor: live view of the {target.kind} {target.path} at "
                f"{server.url} (Ctrl-C to stop)",
                file=sys.stderr,
            )

    try:
        serve_monitor(req, ready=ready)
    except KeyboardInterrupt:
        return 0
    except OSError as exc:  # the port is taken or the address is not this machine's
        raise UsageError(f"--{exc}") from None
    return 0
