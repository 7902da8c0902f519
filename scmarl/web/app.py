"""The web app of ``scmarl serve``: one field's page and JSON API (FastAPI; the ``[web]`` extra).

Routes (the page's links are relative, so the app also works mounted under a prefix):

* ``GET /``: the field page (:mod:`scmarl.web.page`): the zones, today's recommendation and
  its reasons, the chart, the season so far, the form to post a reading, the latest readings.
  Showing it computes today's advice, which keeps the day in the store as ``scmarl advise``
  does (asking again with the same inputs writes nothing).
* ``GET /figure.png``: the chart of :func:`scmarl.advice.report.advice_figure` (drawn on the
  server; the PNG is kept for the same advice and stored season, so a reload draws nothing).
* ``POST /readings``: the page's form (one reading; an HTML form post). A refused reading
  answers the page again with the message above the form (status 4xx); a stored one
  redirects (303) to the page.
* ``GET /api/field``: the field: name, zones and bands, today, scheduler.
* ``GET /api/advice``: today's advice (:meth:`~scmarl.advice.advisor.Advice.to_json`, with
  its store ``version``); computing it stores the day.
* ``GET /api/season``: the season so far (the stored days up to today, read only).
* ``GET /api/readings``: the readings the store holds for the field.
* ``POST /api/readings``: ``{"readings": [{"day": "2022-06-20", "zone": "MZ1", "theta": 0.23,
  "time": "06:30"}, ...]}`` (``Content-Type: application/json``); all or nothing; 201 with
  ``{"added", "posted", "duplicates"}``.

Errors of the JSON API are ``{"detail": "..."}``: 400 a body that is not JSON or not of that
shape, 403 a post from another site (its ``Origin`` is not this server), 404 an unknown route,
413 a body over :data:`~scmarl.web.readings.MAX_BODY_BYTES` (refused from its
``Content-Length``, or as soon as more bytes arrived, never read whole), 415 a body that is
not JSON (API) or not a form (page), 422 a reading that fails a check
(:mod:`scmarl.web.readings`), 503 no advice today (e.g. the weather file ends before today;
the message says why) or a store kept busy by another process.

Files: no route takes a path or a file name from a request, and there is no static-file
route; the app reads only the files its flags name (the field file, weather, sensor log,
forecast, irrigation log) and writes only the store. Every answer carries a
Content-Security-Policy that allows nothing from elsewhere (no script at all, the page's own
style sheet by hash, images from this server).

Threads: the handlers run in the server's thread pool. An
:class:`~scmarl.advice.store.AdviceStore` belongs to the thread that opened it, so each request
opens its own (a few file-system calls); the advisor (whose scheduler keeps state during a
warm-up) and matplotlib's pyplot are not thread safe, so computing the advice and drawing the
chart take one lock.
"""

from __future__ import annotations

import functools
import io
import threading
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from datetime import date
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.concurrency import run_in_threadpool
from starlette.middleware.trustedhost import TrustedHostMiddleware

from scmarl.advice.advisor import Advice
from scmarl.advice.inputs import merge_logs, readings_log
from scmarl.advice.report import SeasonSoFar, advice_figure
from scmarl.advice.store import AdviceStore, Reading, StoreError
from scmarl.web.page import STYLE_HASH, PageView, message_page, render_page
from scmarl.web.readings import (
    MAX_BODY_BYTES,
    ReadingError,
    form_reading,
    json_readings,
    parse_json_body,
)

__all__ = ["CONTENT_SECURITY_POLICY", "AdviceUnavailable", "FieldService", "create_app"]

#: Sent with every answer: nothing from elsewhere, no script, the page's own style sheet.
CONTENT_SECURITY_POLICY = (
    f"default-src 'none'; img-src 'self'; style-src '{STYLE_HASH}'; form-action 'self'; "
    "base-uri 'none'; frame-ancestors 'none'"
)
_SECURITY_HEADERS = (
    (b"content-security-policy", CONTENT_SECURITY_POLICY.encode()),
    (b"x-content-type-options", b"nosniff"),
    # Not no-referrer: with it a browser sends "Origin: null" even on the page's own posts.
    (b"referrer-policy", b"same-origin"),
    (b"x-frame-options", b"DENY"),
)
#: Readings listed on the page (the newest).
RECENT_READINGS = 10
#: Charts kept in memory (one per advice and stored season).
FIGURE_CACHE_SIZE = 8
#: Host names a server bound to the loopback interface answers to (DNS rebinding guard).
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1", "[::1]")
#: The paths whose errors are HTML pages (the others answer JSON).
_HTML_PATHS = ("/", "/readings")
_NO_STORE = {"Cache-Control": "no-store"}


class AdviceUnavailable(RuntimeError):
    """Today's advice cannot be computed (the inputs do not cover today, the store is busy);
    the message says why (the API answers 503 with it, the page shows it)."""


def _payload_too_large(limit: int) -> str:
    return (
        f"the request body is larger than the limit of {limit} bytes ({limit // 1024} KiB); "
        "post fewer readings at a time"
    )


class GuardMiddleware:
    """ASGI middleware: the body limit, the cross-site post check and the security headers.

    * A body over ``limit`` bytes is refused with 413: at once when its ``Content-Length``
      says so, else as soon as the bytes received pass the limit (the rest is never read);
      a body within the limit is handed on to the app as it came.
    * A ``POST`` whose ``Origin`` is another site than the ``Host`` it was sent to is refused
      with 403 (a page elsewhere cannot post readings through the user's browser).
    * Every answer gets :data:`CONTENT_SECURITY_POLICY`, ``nosniff`` and a same-origin
      referrer policy.
    """

    def __init__(self, app: Any, limit: int = MAX_BODY_BYTES) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_guarded(message: dict) -> None:
            if message["type"] == "http.response.start":
                names = {k.lower() for k, _ in message.get("headers", [])}
                extra = [(k, v) for k, v in _SECURITY_HEADERS if k not in names]
                message = {**message, "headers": [*message.get("headers", []), *extra]}
            await send(message)

        headers = {k.lower(): v for k, v in scope.get("headers", [])}
        if scope.get("method") == "POST" and not _same_origin(headers):
            await self._refuse(
                scope, send_guarded, 403, "cross-site post refused: post from this server's page"
            )
            return
        length = headers.get(b"content-length")
        if length is not None:
            try:
                declared = int(length)
            except ValueError:
                await self._refuse(scope, send_guarded, 400, "invalid Content-Length")
                return
            if declared > self.limit:
                await self._refuse(scope, send_guarded, 413, _payload_too_large(self.limit))
                return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.limit:
                await self._refuse(scope, send_guarded, 413, _payload_too_large(self.limit))
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        replayed = False

        async def replay() -> dict:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()  # after the body: the client's disconnect

        await self.app(scope, replay, send_guarded)

    @staticmethod
    async def _refuse(scope: dict, send: Callable, status: int, message: str) -> None:
        if scope.get("path", "") in _HTML_PATHS:
            title = {413: "Upload too large", 403: "Refused"}.get(status, "Bad request")
            response: Response = HTMLResponse(message_page(title, message), status_code=status)
        else:
            response = JSONResponse({"detail": message}, status_code=status)
        # The unread rest of the body makes the connection unusable for another request.
        response.headers["connection"] = "close"

        async def nothing() -> dict:
            return {"type": "http.disconnect"}

        await response(scope, nothing, send)


def _same_origin(headers: Mapping[bytes, bytes]) -> bool:
    """Whether a request comes from this server's own page, or not from a page at all.

    A browser says where a request comes from in ``Sec-Fetch-Site`` (``same-origin``; ``none``
    when the user made it); older browsers send only ``Origin``, which must then be the
    server the request was sent to (its ``Host``). A request with neither is not from a page
    (``curl``, a script), which the same-origin rule of browsers is not about.
    """
    site = headers.get(b"sec-fetch-site")
    if site is not None:
        return site.lower() in (b"same-origin", b"none")
    origin = headers.get(b"origin")
    if origin is None:
        return True
    text = origin.decode("latin-1")
    if text == "null":
        return False
    host = headers.get(b"host", b"").decode("latin-1")
    return urlsplit(text).netloc.lower() == host.lower()


#: ``inputs(day)``: the day's inputs from files (``weather``, ``readings``, ``forecast``,
#: ``applied``: the keyword arguments of :meth:`~scmarl.advice.advisor.Advisor.advise`).
DayInputs = Callable[[date], Mapping[str, Any]]


class FieldService:
    """The field behind the app: its advisor, its store and today.

    Args:
        setup: ``{"advisor", "field", "store"}`` as :func:`scmarl.advice.cli.field_setup`
            returns them; the store is only used for its path (each request opens its own).
        inputs: the day's inputs from the flags' files, read again at every request (the
            files may be updated while the server runs); the readings posted to the store are
            added here.
        today: the day the server advises (``None``: the real date at each request).
    """

    def __init__(
        self, setup: Mapping[str, Any], inputs: DayInputs, today: date | None = None
    ) -> None:
        if setup.get("store") is None:
            raise ValueError("scmarl serve needs a store (field_setup(args, store=True))")
        self._files = inputs
        self.advisor = setup["advisor"]
        self.field = setup["field"]
        self.store_path: Path = Path(setup["store"].path)
        self._today = today
        self._lock = threading.Lock()
        self._figures: OrderedDict[tuple, bytes] = OrderedDict()

    # -- plain facts --------------------------------------------------------------------------

    def today(self) -> date:
        """The day advised now (``--day``, else the real date)."""
        return self._today if self._today is not None else date.today()

    @property
    def zone_names(self) -> tuple[str, ...]:
        return tuple(self.field.zone_names)

    def bands(self) -> tuple[list[float], list[float]]:
        """Each zone's band [m³/m³] (lower, upper)."""
        return [z.nu_lo for z in self.field.zones], [z.nu_hi for z in self.field.zones]

    def open_store(self) -> AdviceStore:
        """A store connection for the calling thread (close it after use)."""
        return AdviceStore(self.store_path)

    def field_json(self) -> dict[str, Any]:
        """``GET /api/field``."""
        return {
            "name": self.advisor.field_name,
            "field_id": self.advisor.field_id,
            "today": self.today().isoformat(),
            "scheduler": self.advisor.scheduler_label,
            "zones": [
                {
                    "name": z.name,
                    "band_lo": z.nu_lo,
                    "band_hi": z.nu_hi,
                    "area": z.area,
                    "u_min_mm": z.u_min_mm,
                    "u_max_mm": z.u_max_mm,
                }
                for z in self.field.zones
            ],
            "store": self.store_path.name,
            "max_body_bytes": MAX_BODY_BYTES,
        }

    # -- advice -------------------------------------------------------------------------------

    def _inputs(self, store: AdviceStore, day: date) -> dict[str, Any]:
        """The day's inputs: the files of the flags and the store's readings, up to ``day``
        (readings dated later, posted when the server's today was later, are not yet known)."""
        inputs = dict(self._files(day))
        if inputs.get("readings") is not None:
            inputs["readings"] = inputs["readings"].until(day)
        posted = readings_log(store.readings(self.advisor.field_id, until=day), self.zone_names)
        inputs["readings"] = merge_logs(inputs.get("readings"), posted)
        return inputs

    def _season(self, store: AdviceStore, day: date) -> tuple[SeasonSoFar | None, tuple]:
        """The stored days up to ``day`` and what identifies them (day, version)."""
        records = store.history(self.advisor.field_id, until=day)
        key = tuple((r.day, r.version) for r in records)
        days = [Advice.from_json(r.advice) for r in records]
        return (SeasonSoFar.from_advice(days) if days else None), key

    def advise(self, day: date | None = None) -> tuple[Advice, SeasonSoFar | None, tuple]:
        """Today's advice (stored as ``scmarl advise`` stores it) and the season so far.

        Raises:
            AdviceUnavailable: the inputs cannot give the advice of ``day`` (the message says
                why: a weather file ending before it, an unreadable file, a busy store).
        """
        day = day or self.today()
        try:
            with self._lock, self.open_store() as store:
                advice = self.advisor.advise(day, store=store, **self._inputs(store, day))
                season, key = self._season(store, day)
        except (ValueError, OSError) as err:  # StoreError is a ValueError
            raise AdviceUnavailable(f"cannot advise {day}: {err}") from err
        return advice, season, key

    def figure_png(self) -> bytes:
        """The chart of today's advice and the stored season (PNG bytes)."""
        advice, season, key = self.advise()
        cache_key = (advice.inputs_sha256, advice.version, key)
        with self._lock:
            png = self._figures.get(cache_key)
            if png is None:
                buf = io.BytesIO()
                advice_figure(advice, season).savefig(buf, format="png")
                png = buf.getvalue()
                self._figures[cache_key] = png
                while len(self._figures) > FIGURE_CACHE_SIZE:
                    self._figures.popitem(last=False)
            self._figures.move_to_end(cache_key)
        return png

    def season_json(self) -> dict[str, Any]:
        """``GET /api/season``: the stored days up to today (read only)."""
        day = self.today()
        try:
            with self.open_store() as store:
                season, _ = self._season(store, day)
        except ValueError as err:
            raise AdviceUnavailable(f"cannot read the season: {err}") from err
        zones = self.zone_names
        totals: dict[str, Any] = (
            season.totals()
            if season is not None
            else {
                "days": 0,
                "events": 0,
                "water_mm": dict.fromkeys(zones, 0.0),
                "days_below_band": dict.fromkeys(zones, 0),
                "days_above_band": dict.fromkeys(zones, 0),
            }
        )
        first = None if season is None else season.dates[0].isoformat()
        return {"day": day.isoformat(), "first_day": first, **totals}

    # -- readings -----------------------------------------------------------------------------

    def add_readings(self, readings: Sequence[Reading]) -> int:
        """Store checked readings, all or none; the number added (duplicates are skipped).

        Raises:
            ReadingError: 422, a zone the stored field lacks (checked again by the store).
            AdviceUnavailable: the store cannot be written (busy).
        """
        try:
            with self.open_store() as store:
                return store.add_readings(self.advisor.field_id, list(readings))
        except StoreError as err:
            raise AdviceUnavailable(f"the readings were not stored: {err}") from err
        except ValueError as err:
            raise ReadingError(str(err)) from err

    def readings(self) -> list[Reading]:
        """Every reading the store holds for the field (by day, time, zone)."""
        with self.open_store() as store:
            return store.readings(self.advisor.field_id)

    # -- the page -----------------------------------------------------------------------------

    def page(
        self,
        *,
        notice: str | None = None,
        error: str | None = None,
        form: Mapping[str, str] | None = None,
    ) -> tuple[str, int]:
        """The field page's HTML and its status (503 when there is no advice today)."""
        advice = season = None
        advice_error = None
        try:
            advice, season, _ = self.advise()
        except AdviceUnavailable as err:
            advice_error = str(err)
        try:
            readings = self.readings()
        except ValueError:
            readings = []
        lo, hi = self.bands()
        view = PageView(
            field_name=self.advisor.field_name,
            zone_names=self.zone_names,
            band_lo=lo,
            band_hi=hi,
            today=self.today(),
            scheduler=self.advisor.scheduler_label,
            store=self.store_path.name,
            advice=advice,
            advice_error=advice_error,
            season=None if season is None else season.totals(),
            readings=list(reversed(readings[-RECENT_READINGS:])),
            n_readings=len(readings),
            notice=notice,
            error=error,
            form=dict(form or {}),
            max_body_bytes=MAX_BODY_BYTES,
        )
        return render_page(view), 503 if advice is None else 200


def _reading_json(r: Reading) -> dict[str, Any]:
    return {
        "day": r.day.isoformat(),
        "zone": r.zone,
        "theta": r.theta,
        "time": r.time,
        "source": r.source,
    }


def _media_type(request: Request) -> str:
    return request.headers.get("content-type", "").split(";")[0].strip().lower()


def _stored_notice(text: str | None) -> str | None:
    """The page's notice after a stored form post (``?stored=N``; anything else: none)."""
    if text is None or not text.isdigit() or len(text) > 6:
        return None
    n = int(text)
    if n == 0:
        return "That reading was already stored: nothing new."
    return f"Stored {n} reading{'s' if n > 1 else ''}; the advice below uses it."


def create_app(
    setup: Mapping[str, Any],
    *,
    inputs: DayInputs,
    today: date | None = None,
    allowed_hosts: Sequence[str] | None = None,
) -> FastAPI:
    """The FastAPI app of one field (:func:`scmarl.web.cli.build_app` makes it from the
    ``serve`` flags).

    Args:
        setup: ``{"advisor", "field", "store"}`` (:func:`scmarl.advice.cli.field_setup` with
            a store); only the store's path is used.
        inputs: ``inputs(day)``, the day's inputs from files (see :class:`FieldService`).
        today: the day advised (``--day``); ``None``: the real date at each request.
        allowed_hosts: the ``Host`` names answered (others get 400, against DNS rebinding);
            ``None``: any (``scmarl serve`` passes :data:`LOOPBACK_HOSTS` when it listens on
            the loopback interface).

    Returns:
        The app (``app.state.service`` is its :class:`FieldService`).
    """
    service = FieldService(setup, inputs, today)
    app = FastAPI(
        title=f"scmarl field {service.advisor.field_name}",
        docs_url=None,  # the interactive docs load their scripts from a CDN
        redoc_url=None,
        openapi_url=None,
    )
    app.state.service = service

    @app.exception_handler(AdviceUnavailable)
    async def _unavailable(request: Request, err: AdviceUnavailable) -> JSONResponse:
        return JSONResponse({"detail": str(err)}, status_code=503, headers=_NO_STORE)

    @app.exception_handler(ReadingError)
    async def _refused(request: Request, err: ReadingError) -> JSONResponse:
        return JSONResponse({"detail": str(err)}, status_code=err.status)

    @app.get("/", response_class=HTMLResponse)
    def page(request: Request) -> HTMLResponse:
        notice = _stored_notice(request.query_params.get("stored"))
        text, status = service.page(notice=notice)
        return HTMLResponse(text, status_code=status, headers=_NO_STORE)

    @app.get("/figure.png")
    def figure() -> Response:
        return Response(service.figure_png(), media_type="image/png", headers=_NO_STORE)

    @app.post("/readings", response_class=HTMLResponse)
    async def post_form(request: Request) -> Response:
        kind = _media_type(request)
        values: dict[str, str] = {}
        try:
            if kind not in ("application/x-www-form-urlencoded", "multipart/form-data"):
                raise ReadingError(
                    "the form must be posted as application/x-www-form-urlencoded or "
                    "multipart/form-data",
                    status=415,
                )
            try:
                form = await request.form(max_files=0, max_fields=16)
            except Exception as err:  # starlette's HTTPException / MultiPartException
                raise ReadingError(
                    f"unreadable form: {getattr(err, 'detail', None) or err}", status=400
                ) from None
            values = {k: v for k, v in form.items() if isinstance(v, str) and len(v) <= 200}
            reading = form_reading(form, service.zone_names, service.today())
            added = await run_in_threadpool(service.add_readings, [reading])
        except (ReadingError, AdviceUnavailable) as err:
            status = err.status if isinstance(err, ReadingError) else 503
            page = functools.partial(service.page, error=str(err), form=values)
            text, _ = await run_in_threadpool(page)
            return HTMLResponse(text, status_code=status, headers=_NO_STORE)
        return RedirectResponse(f"./?stored={added}", status_code=303)

    @app.get("/api/field")
    def api_field() -> dict[str, Any]:
        return service.field_json()

    @app.get("/api/advice")
    def api_advice() -> JSONResponse:
        advice, _, _ = service.advise()
        return JSONResponse(advice.to_json(), headers=_NO_STORE)

    @app.get("/api/season")
    def api_season() -> JSONResponse:
        return JSONResponse(service.season_json(), headers=_NO_STORE)

    @app.get("/api/readings")
    def api_readings() -> JSONResponse:
        rows = [_reading_json(r) for r in service.readings()]
        return JSONResponse({"count": len(rows), "readings": rows}, headers=_NO_STORE)

    @app.post("/api/readings", status_code=201)
    async def api_post_readings(request: Request) -> JSONResponse:
        if _media_type(request) != "application/json":
            raise HTTPException(
                415,
                'post the readings as JSON (Content-Type: application/json): {"readings": '
                '[{"day": "YYYY-MM-DD", "zone": ..., "theta": ...}]}',
            )
        data = parse_json_body(await request.body())
        readings = json_readings(data, service.zone_names, service.today())
        added = await run_in_threadpool(service.add_readings, readings)
        body = {"added": added, "posted": len(readings), "duplicates": len(readings) - added}
        return JSONResponse(body, status_code=201)

    if allowed_hosts is not None:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=list(allowed_hosts))
    # Added last, so it runs first (outermost): the limit and the headers apply to every answer.
    app.add_middleware(GuardMiddleware, limit=MAX_BODY_BYTES)
    return app
