"""The browser map's command-line side: ``--web``/``--web-port`` for ``fleet run`` and
``fleet watch``, and ``fleet view OUT_DIR`` (see :mod:`fleet.web_map`).

Each prints one line when the page is up, for a person and a script alike::

    web map: http://127.0.0.1:8765/ (live)
    web map: http://127.0.0.1:8765/ (replay of out/pipeline; Ctrl-C to stop)
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading

from .web_map import ReplaySource, WebMap, WebMapError

__all__ = ["add_web_options", "add_view_subcommand", "web_port", "print_url"]

EXIT_OK, EXIT_FAILED, EXIT_INVALID = 0, 1, 2


def web_port(text: str) -> int:
    """``--web-port``: 0 (a free port) to 65535."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a port number 0..65535") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{v}: expected a port number 0..65535 (0: a free "
                                         f"port)")
    return v


def add_web_options(p: argparse.ArgumentParser) -> None:
    """``--web`` and ``--web-port`` on a parser."""
    g = p.add_argument_group("live map in the browser")
    g.add_argument("--web", action="store_true",
                   help="serve a live map of the fleet on 127.0.0.1 (its address is printed "
                        "to stderr)")
    g.add_argument("--web-port", type=web_port, default=0, metavar="P",
                   help="the map's port (default 0: a free port)")


def print_url(m: WebMap, what: str, stream=None) -> None:
    print(f"web map: {m.url} ({what})", file=stream or sys.stderr, flush=True)


def _cmd_view(args) -> int:
    try:
        m = WebMap(ReplaySource(args.out_dir), port=args.port)
    except WebMapError as exc:
        print(f"fleet view: error: {exc}", file=sys.stderr)
        return EXIT_INVALID
    stop = threading.Event()
    old = signal.signal(signal.SIGTERM, lambda *a: stop.set())
    try:
        print_url(m, f"replay of {args.out_dir}; Ctrl-C to stop", sys.stdout)
        stop.wait(args.duration if args.duration else None)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        m.close()
    return EXIT_OK


def add_view_subcommand(sub) -> None:
    p = sub.add_parser("view", help="replay a finished run's outputs as a map in the browser",
                       description="Serve the map of 'fleet run --web' on 127.0.0.1 for an "
                                   "output directory of 'fleet sim' or 'fleet run', with a "
                                   "time slider and a play button; open the printed address "
                                   "(add ?t=SECONDS to open at a mission time).")
    p.add_argument("out_dir", metavar="OUT_DIR", help="the --out directory of a run")
    p.add_argument("--port", type=web_port, default=0, metavar="P",
                   help="port on 127.0.0.1 (default 0: a free port)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="stop serving after S seconds (default 0: until Ctrl-C or SIGTERM)")
    p.set_defaults(gcs_handler=_cmd_view)
