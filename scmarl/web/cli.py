"""``scmarl serve``: a web page for the field (the parser imports nothing heavy).

Examples::

    scmarl serve --field-csv field.csv --weather weather.csv       # http://127.0.0.1:8000/
    scmarl serve --day 2022-06-20 --store demo.sqlite               # the built-in 2022 season
    scmarl serve --host 0.0.0.0 --port 8080 ...                     # the page has no login!

The server needs the ``[web]`` extra (``pip install 'scmarl[web]'``: FastAPI, uvicorn,
python-multipart). It takes the field flags of ``scmarl advise`` and keeps its days in the same
store; routes and limits are in :mod:`scmarl.web.app`.
"""

from __future__ import annotations

import argparse
import ipaddress
import sys
from collections.abc import Sequence
from datetime import date
from typing import TYPE_CHECKING

from scmarl.advice.cli import add_field_inputs, iso_day
from scmarl.cli_support import lazy_handler

if TYPE_CHECKING:  # the web framework is imported when the server starts, never by the parser
    from fastapi import FastAPI

#: The address ``serve`` listens on by default: this machine only.
DEFAULT_HOST = "127.0.0.1"
#: The port ``serve`` listens on by default.
DEFAULT_PORT = 8000


def port_number(text: str) -> int:
    """A TCP port 1–65535 (``argparse`` type).

    Examples:
        >>> port_number("8000")
        8000
    """
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 1 to 65535, got {port}")
    return port


def is_loopback(host: str) -> bool:
    """Whether ``host`` is this machine only (``127.0.0.0/8``, ``::1``, ``localhost``).

    Examples:
        >>> is_loopback("127.0.0.1"), is_loopback("localhost"), is_loopback("0.0.0.0")
        (True, True, False)
    """
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def add_serve_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``scmarl serve``."""
    p = sub.add_parser(
        "serve",
        help="a web page for the field: today's advice, the chart, the season, posting readings",
        description="A web page (and a JSON API) for one field: the zones, today's advice and "
        "why, θ_RZ so far and over the next days against the band, the season so far, and a "
        "form to post readings. Needs the [web] extra (pip install 'scmarl[web]').",
    )
    p.add_argument(
        "--host",
        default=DEFAULT_HOST,
        help="the address to listen on (default %(default)s: this machine only; the page has no "
        "login, anyone who reaches it can post readings)",
    )
    p.add_argument(
        "--port", type=port_number, default=DEFAULT_PORT, help="the port (default %(default)s)"
    )
    p.add_argument(
        "--day",
        type=iso_day,
        default=None,
        help="fix 'today' to this day (demos, tests; default: the real date at each request)",
    )
    add_field_inputs(p)
    p.set_defaults(func=lazy_handler("scmarl.web.cli", "serve_command"))


def build_app(
    args: argparse.Namespace,
    *,
    today: date | None = None,
    allowed_hosts: Sequence[str] | None = None,
) -> FastAPI:
    """The FastAPI app of the ``serve`` flags (:func:`scmarl.web.app.create_app`).

    The field, the scheduler and the store come from :func:`scmarl.advice.cli.field_setup`
    (the store is created and the field registered now); the day's files are read again at
    every request with :func:`scmarl.advice.cli.day_inputs`.

    Args:
        args: the parsed ``serve`` flags.
        today: the day advised (``None``: the real date at each request).
        allowed_hosts: the ``Host`` names answered (``None``: any).
    """
    from scmarl.advice.cli import day_inputs, field_setup
    from scmarl.web.app import create_app

    setup = field_setup(args, store=True)
    setup["store"].close()  # a store belongs to its thread: each request opens its own
    advisor = setup["advisor"]

    def inputs(day: date) -> dict:
        return day_inputs(args, advisor, None, day)

    return create_app(setup, inputs=inputs, today=today, allowed_hosts=allowed_hosts)


def _url(host: str, port: int) -> str:
    shown = f"[{host}]" if ":" in host and not host.startswith("[") else host
    return f"http://{shown}:{port}/"


def serve_command(args: argparse.Namespace) -> int:
    """``scmarl serve``: run the field's web server until Ctrl-C."""
    try:
        import uvicorn  # noqa: F401 - the extra is installed: say so before any work

        from scmarl.web.app import LOOPBACK_HOSTS
    except ImportError as err:
        raise SystemExit(
            f"scmarl serve needs the web extra: pip install 'scmarl[web]' ({err})"
        ) from None
    local = is_loopback(args.host)
    app = build_app(args, today=args.day, allowed_hosts=LOOPBACK_HOSTS if local else None)
    service = app.state.service
    if not local:
        print(
            f"scmarl serve: listening on {args.host}, not only this machine: the page has no "
            "login, anyone who can reach it can read the advice and post readings",
            file=sys.stderr,
        )
    day = f"today fixed to {args.day}" if args.day else "today is the real date"
    print(
        f"scmarl serve: field {service.advisor.field_name!r} "
        f"({', '.join(service.zone_names)}) on {_url(args.host, args.port)} ({day}; store "
        f"{service.store_path}); Ctrl-C stops",
        flush=True,
    )
    run_server(app, args.host, args.port)
    return 0


def run_server(app: FastAPI, host: str, port: int) -> None:
    """Serve ``app`` on ``host:port`` until Ctrl-C (uvicorn)."""
    import uvicorn

    uvicorn.run(app, host=host, port=port, server_header=False, log_level="info")
