"""``scmarl serve`` (scmarl/web) through its ASGI app, without a server: the page, the chart, the
JSON API; posted readings change the advice; every bad input gets a 4xx with a clear message
and stores nothing; uploads over the limit get 413 unread; no request reaches a file."""

from __future__ import annotations

import asyncio
import dataclasses
import html
import re
import sqlite3
import struct
import warnings
from datetime import date
from pathlib import Path

import pytest

from scmarl.cli import build_parser, main
from scmarl.field import Field
from scmarl.web.app import LOOPBACK_HOSTS, GuardMiddleware, create_app
from scmarl.web.cli import build_app
from scmarl.web.readings import MAX_BODY_BYTES

#: The server's today in these tests (the built-in 2022 weather covers it).
TODAY = date(2022, 6, 20)
#: A zone name that needs escaping in HTML (zone names come from the field file).
ODD_ZONE = '<b>MZ2</b> & "co"'


def _client(app, **kwargs):
    with warnings.catch_warnings():  # starlette suggests httpx2; httpx is what the dev extra has
        warnings.filterwarnings("ignore", message=".*httpx.*starlette.testclient")
        from fastapi.testclient import TestClient
    return TestClient(app, **kwargs)


def _serve_args(folder: Path, *extra: str):
    return build_parser().parse_args(
        ["serve", "--field-csv", str(folder / "field.csv"), "--store", str(folder / "s.sqlite")]
        + ["--field-name", "north <40>", "--day", TODAY.isoformat(), *extra]
    )


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """One app on a Lethbridge field whose zone 2 has a name that needs escaping."""
    folder = tmp_path_factory.mktemp("web")
    lethbridge = Field.lethbridge()
    zones = list(lethbridge.zones)
    zones[1] = dataclasses.replace(zones[1], name=ODD_ZONE)
    lethbridge.with_zones(zones).to_csv(folder / "field.csv")
    args = _serve_args(folder)
    app = build_app(args, today=args.day)
    client = _client(app)
    assert client.get("/api/advice").status_code == 200  # today stored: later pages write nothing
    return {"app": app, "client": client, "store": folder / "s.sqlite", "folder": folder}


def _rows(store: Path) -> dict[str, int]:
    """The store's rows per table."""
    con = sqlite3.connect(store)
    try:
        return {
            t: con.execute(f"SELECT count(*) FROM {t}").fetchone()[0]
            for t in ("fields", "days", "readings")
        }
    finally:
        con.close()


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n", data[:16]
    return struct.unpack(">II", data[16:24])


# ---------------------------------------------------------------------------- the page


def test_the_page_shows_the_zones_the_recommendation_and_the_chart(served):
    client = served["client"]
    page = client.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    advice = client.get("/api/advice").json()
    text = page.text
    assert advice["reasons"][0] in text and "id='decision'" in text
    for reason in advice["reasons"][1:]:
        assert html.escape(reason) in text
    for zone in ("MZ1", "MZ3"):
        assert f"<th scope='row'>{zone}</th>" in text
    assert "<img id='figure' src='figure.png'" in text
    assert "The season so far" in text and "irrigation event(s)" in text
    assert "<form method='post' action='readings'" in text and "name='theta'" in text


def test_user_strings_are_escaped(served):
    text = served["client"].get("/").text
    assert html.escape(ODD_ZONE) in text and ODD_ZONE not in text
    assert "north &lt;40&gt;" in text and "north <40>" not in text
    assert "<b>" not in text


def test_the_page_needs_nothing_from_elsewhere(served):
    response = served["client"].get("/")
    text = response.text
    links = re.findall(r"(?:src|href|action)=['\"]([^'\"]*)", text)
    assert links and all("//" not in link and ":" not in link for link in links), links
    assert "<script" not in text and "@import" not in text and "url(" not in text
    csp = response.headers["content-security-policy"]
    assert "default-src 'none'" in csp and "script-src" not in csp
    assert response.headers["x-content-type-options"] == "nosniff"
    # FastAPI's interactive docs load scripts from a CDN: they are off.
    for path in ("/docs", "/redoc", "/openapi.json"):
        assert served["client"].get(path).status_code == 404


def test_the_figure_is_a_png_of_the_advice(served):
    response = served["client"].get("/figure.png")
    assert response.status_code == 200 and response.headers["content-type"] == "image/png"
    width, height = _png_size(response.content)
    assert width >= 600 and height >= 400 and len(response.content) > 20_000


def test_the_field_and_season_api(served):
    client = served["client"]
    info = client.get("/api/field").json()
    assert [z["name"] for z in info["zones"]] == ["MZ1", ODD_ZONE, "MZ3"]
    assert info["zones"][0]["band_lo"] < info["zones"][0]["band_hi"]
    assert info["today"] == TODAY.isoformat() and info["max_body_bytes"] == MAX_BODY_BYTES
    season = client.get("/api/season").json()
    assert season["day"] == TODAY.isoformat() and season["days"] >= 1
    assert set(season["water_mm"]) == {"MZ1", ODD_ZONE, "MZ3"}


# ---------------------------------------------------------------------------- posting readings


def test_posted_readings_are_stored_and_change_the_advice(served):
    client, store = served["client"], served["store"]
    before = client.get("/api/advice").json()
    rows = _rows(store)
    body = {
        "readings": [
            {"day": TODAY.isoformat(), "zone": "MZ1", "theta": 0.16, "time": "06:30"},
            {"day": "2022-06-19", "zone": ODD_ZONE, "theta": 0.17, "source": "probe-2"},
        ]
    }
    response = client.post("/api/readings", json=body)
    assert response.status_code == 201, response.text
    assert response.json() == {"added": 2, "posted": 2, "duplicates": 0}
    assert _rows(store)["readings"] == rows["readings"] + 2
    again = client.post("/api/readings", json=body)  # the same readings: stored once
    assert again.status_code == 201 and again.json()["added"] == 0
    after = client.get("/api/advice").json()
    assert after["version"] == before["version"] + 1
    assert after["theta_rz"][0] < before["theta_rz"][0] - 0.01
    stored = client.get("/api/readings").json()["readings"]
    assert {
        "day": "2022-06-20",
        "zone": "MZ1",
        "theta": 0.16,
        "time": "06:30",
        "source": "api",
    } in (stored)


def test_the_form_stores_a_reading_and_shows_it(served):
    client, store = served["client"], served["store"]
    rows = _rows(store)
    form = {"day": "2022-06-18", "zone": "MZ3", "theta": "0.251", "time": "07:15"}
    response = client.post("/readings", data=form, follow_redirects=False)
    assert response.status_code == 303 and response.headers["location"] == "./?stored=1"
    assert _rows(store)["readings"] == rows["readings"] + 1
    page = client.get("/?stored=1")
    assert "Stored 1 reading" in page.text and "0.251" in page.text and "07:15" in page.text
    assert "web form" in page.text


#: JSON API posts refused: (body, status, words of the message).
BAD_JSON = [
    ({"day": "2022-06-20", "zone": "MZ1", "theta": "abc"}, 422, "must be a number"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": 1.5}, 422, "in [0, 1]"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": -0.01}, 422, "in [0, 1]"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": True}, 422, "must be a number"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": None}, 422, "must be a number"),
    ({"day": "2022-13-01", "zone": "MZ1", "theta": 0.2}, 422, "not a calendar date"),
    ({"day": "20/06/2022", "zone": "MZ1", "theta": 0.2}, 422, "YYYY-MM-DD"),
    ({"day": 20220620, "zone": "MZ1", "theta": 0.2}, 422, "YYYY-MM-DD"),
    ({"day": "2022-06-21", "zone": "MZ1", "theta": 0.2}, 422, "cannot be from the future"),
    ({"day": "2022-06-20", "zone": "MZ9", "theta": 0.2}, 422, "unknown zone 'MZ9'"),
    ({"day": "2022-06-20", "zone": "mz1", "theta": 0.2}, 422, "unknown zone"),
    ({"day": "2022-06-20", "zone": "MZ1"}, 422, "missing theta"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": 0.2, "thetha": 1}, 422, "unknown key"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": 0.2, "time": "25:00"}, 422, "time of day"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": 0.2, "time": "6h30"}, 422, "HH:MM"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": 0.2, "source": ""}, 422, "source"),
]


@pytest.mark.parametrize("reading, status, words", BAD_JSON)
def test_a_bad_reading_is_refused_and_nothing_of_its_batch_is_stored(
    served, reading, status, words
):
    client, store = served["client"], served["store"]
    rows = _rows(store)
    good = {"day": "2022-06-20", "zone": "MZ3", "theta": 0.26}
    response = client.post("/api/readings", json={"readings": [good, reading]})
    assert response.status_code == status, response.text
    detail = response.json()["detail"]
    assert isinstance(detail, str) and words in detail and detail.startswith("readings[1]")
    assert _rows(store) == rows


#: Bodies of another shape: (raw body, content type, status, words of the message).
BAD_BODIES = [
    (b'{"readings": [', "application/json", 400, "not JSON"),
    (
        b'{"readings": [{"day": "2022-06-20", "zone": "MZ1", "theta": NaN}]}',
        "application/json",
        400,
        "NaN",
    ),
    (b"\xff\xfe", "application/json", 400, "UTF-8"),
    (b"[]", "application/json", 400, '{"readings": [...]}'),
    (b'{"readings": []}', "application/json", 400, "non-empty list"),
    (b'{"readings": [1]}', "application/json", 400, "must be an object"),
    (b'{"readings": [], "x": 1}', "application/json", 400, "one key"),
    (b'{"readings": []}', "text/plain", 415, "Content-Type: application/json"),
    (b"day=2022-06-20&zone=MZ1&theta=0.2", "application/x-www-form-urlencoded", 415, "JSON"),
]


@pytest.mark.parametrize("body, kind, status, words", BAD_BODIES)
def test_a_body_of_another_shape_is_refused(served, body, kind, status, words):
    client, store = served["client"], served["store"]
    rows = _rows(store)
    response = client.post("/api/readings", content=body, headers={"content-type": kind})
    assert response.status_code == status, response.text
    assert words in response.json()["detail"]
    assert _rows(store) == rows


#: Form posts refused: (form, status, words of the message shown on the page).
BAD_FORMS = [
    ({"day": "2022-06-20", "zone": "MZ1", "theta": "abc"}, 422, "must be a number"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": "0,25"}, 422, "must be a number"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": "nan"}, 422, "must be a number"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": "1.2"}, 422, "in [0, 1]"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": ""}, 422, "theta: missing"),
    ({"day": "June 20", "zone": "MZ1", "theta": "0.2"}, 422, "YYYY-MM-DD"),
    ({"day": "2022-02-30", "zone": "MZ1", "theta": "0.2"}, 422, "not a calendar date"),
    ({"day": "2022-07-01", "zone": "MZ1", "theta": "0.2"}, 422, "cannot be from the future"),
    ({"day": "2022-06-20", "zone": "<i>MZ9</i>", "theta": "0.2"}, 422, "unknown zone"),
    ({"day": "2022-06-20", "theta": "0.2"}, 422, "unknown zone"),
    ({"day": "2022-06-20", "zone": "MZ1", "theta": "0.2", "time": "noon"}, 422, "HH:MM"),
]


@pytest.mark.parametrize("form, status, words", BAD_FORMS)
def test_a_bad_form_post_shows_the_message_on_the_page_and_stores_nothing(
    served, form, status, words
):
    client, store = served["client"], served["store"]
    rows = _rows(store)
    response = client.post("/readings", data=form, follow_redirects=False)
    assert response.status_code == status
    assert response.headers["content-type"].startswith("text/html")
    text = response.text
    message = re.search(r"<p class='notice error' id='form-error' role='alert'>(.*?)</p>", text)
    assert message is not None and "Not stored:" in message.group(1)
    assert html.escape(words) in message.group(1), message.group(1)
    assert "<i>" not in text  # the posted zone is echoed escaped
    assert f"value='{html.escape(form['theta'])}'" in text  # the form is filled in again
    assert _rows(store) == rows


def test_a_form_post_of_another_kind_is_refused_on_the_page(served):
    client, store = served["client"], served["store"]
    rows = _rows(store)
    response = client.post("/readings", json={"day": "2022-06-20", "zone": "MZ1", "theta": 0.2})
    assert response.status_code == 415 and "x-www-form-urlencoded" in response.text
    assert _rows(store) == rows


def test_a_post_from_another_site_is_refused(served):
    client, store = served["client"], served["store"]
    rows = _rows(store)
    evil = {"origin": "http://evil.example"}
    form = {"day": "2022-06-20", "zone": "MZ1", "theta": "0.2"}
    response = client.post("/readings", data=form, headers=evil)
    assert response.status_code == 403 and "cross-site" in response.text
    body = {"readings": [{"day": "2022-06-20", "zone": "MZ1", "theta": 0.2}]}
    response = client.post("/api/readings", json=body, headers={"origin": "null"})
    assert response.status_code == 403 and "cross-site" in response.json()["detail"]
    for site in ("cross-site", "same-site"):  # what a browser says of a post from elsewhere
        response = client.post("/readings", data=form, headers={"sec-fetch-site": site})
        assert response.status_code == 403
    assert _rows(store) == rows
    for headers in (
        {"origin": "http://testserver"},
        {"origin": "null", "sec-fetch-site": "same-origin"},  # the page's own post
    ):
        same = client.post("/readings", data=form, headers=headers, follow_redirects=False)
        assert same.status_code == 303
    assert _rows(store)["readings"] <= rows["readings"] + 1


# ---------------------------------------------------------------------------- oversized bodies


def _big_json(n_bytes: int) -> bytes:
    reading = b'{"day": "2022-06-20", "zone": "MZ1", "theta": 0.2},'
    body = b'{"readings": [' + reading * (n_bytes // len(reading) + 1)
    return body[:-1] + b"]}"


def test_an_oversized_post_gets_413_and_stores_nothing(served):
    client, store = served["client"], served["store"]
    rows = _rows(store)
    body = _big_json(MAX_BODY_BYTES + 1)
    response = client.post(
        "/api/readings", content=body, headers={"content-type": "application/json"}
    )
    assert response.status_code == 413
    assert "64 KiB" in response.json()["detail"]
    form = client.post(
        "/readings", data={"day": "2022-06-20", "zone": "MZ1", "theta": "0." + "1" * MAX_BODY_BYTES}
    )
    assert form.status_code == 413 and "Upload too large" in form.text and "64 KiB" in form.text

    def chunks():  # no Content-Length: counted as it arrives
        for _ in range(8):
            yield b" " * (MAX_BODY_BYTES // 4)

    streamed = client.post(
        "/api/readings", content=chunks(), headers={"content-type": "application/json"}
    )
    assert streamed.status_code == 413
    assert _rows(store) == rows
    # Just within the limit: read and checked (a duplicate reading is stored once).
    ok = _big_json(MAX_BODY_BYTES - 200)
    assert len(ok) <= MAX_BODY_BYTES
    response = client.post(
        "/api/readings", content=ok, headers={"content-type": "application/json"}
    )
    assert response.status_code == 201 and response.json()["added"] <= 1


def _asgi(app, method: str, path: str, chunks=(), headers=()):
    """Call an ASGI app directly (a raw path, as sent); the status, the body and how many
    request chunks the app took."""
    taken = 0
    sent: list[dict] = []

    async def receive() -> dict:
        nonlocal taken
        if taken < len(chunks):
            taken += 1
            return {
                "type": "http.request",
                "body": chunks[taken - 1],
                "more_body": taken < len(chunks),
            }
        if taken == len(chunks) == 0:
            taken = -1
            return {"type": "http.request", "body": b"", "more_body": False}
        await asyncio.sleep(3600)  # the client waits

    async def send(message: dict) -> None:
        sent.append(message)

    scope = {
        "type": "http",
        "asgi": {"version": "3.0"},
        "http_version": "1.1",
        "method": method,
        "scheme": "http",
        "path": path,
        "raw_path": path.encode(),
        "query_string": b"",
        "root_path": "",
        "headers": [(b"host", b"testserver"), *headers],
        "client": ("127.0.0.1", 1234),
        "server": ("testserver", 80),
    }
    asyncio.run(asyncio.wait_for(app(scope, receive, send), 60))
    start = next(m for m in sent if m["type"] == "http.response.start")
    body = b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body")
    return start["status"], body, max(taken, 0)


def test_an_oversized_body_is_not_read_whole():
    """The guard stops reading once the limit is passed (and reads nothing when the
    Content-Length says it is too large)."""
    seen = []

    async def app(scope, receive, send):  # would read everything
        seen.append(scope["path"])

    guard = GuardMiddleware(app, limit=MAX_BODY_BYTES)
    chunk = b"x" * 16_384
    many = [chunk] * 64  # 1 MiB
    status, body, taken = _asgi(guard, "POST", "/api/readings", many)
    assert status == 413 and b"64 KiB" in body
    assert taken == MAX_BODY_BYTES // len(chunk) + 1 and not seen
    declared = [(b"content-length", str(len(chunk) * 64).encode())]
    status, _, taken = _asgi(guard, "POST", "/api/readings", many, headers=declared)
    assert status == 413 and taken == 0 and not seen


# ---------------------------------------------------------------------------- no files


TRAVERSALS = [
    "/../../etc/passwd",
    "/static/..%2f..%2f..%2fetc%2fpasswd",
    "/static/../../../etc/passwd",
    "/figure.png/../../etc/passwd",
    "/%2e%2e/%2e%2e/etc/passwd",
    "/api/..%2f..%2fetc%2fpasswd",
    "/..%5c..%5cetc%5cpasswd",
    "//etc/passwd",
    "/etc/passwd",
]


@pytest.mark.parametrize("path", TRAVERSALS)
def test_no_path_reads_a_file(served, path):
    app = served["app"]
    status, body, _ = _asgi(app, "GET", path)
    assert status == 404 and b"root:" not in body
    response = served["client"].get(path)
    assert response.status_code == 404 and "root:" not in response.text


def test_no_route_takes_a_path_or_serves_files(served):
    from starlette.routing import Mount, Route

    routes = served["app"].routes
    assert all(isinstance(r, Route) and not isinstance(r, Mount) for r in routes)
    assert all("{" not in r.path for r in routes), [r.path for r in routes]
    assert sorted((r.path, m) for r in routes for m in r.methods if m != "HEAD") == [
        ("/", "GET"),
        ("/api/advice", "GET"),
        ("/api/field", "GET"),
        ("/api/readings", "GET"),
        ("/api/readings", "POST"),
        ("/api/season", "GET"),
        ("/figure.png", "GET"),
        ("/readings", "POST"),
    ]


# ---------------------------------------------------------------------------- the command line


def test_serve_listens_on_this_machine_by_default(tmp_path, monkeypatch):
    args = build_parser().parse_args(["serve"])
    assert (args.host, args.port, args.day) == ("127.0.0.1", 8000, None)
    import uvicorn

    calls = []
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: calls.append((app, kw)))
    monkeypatch.chdir(tmp_path)  # the default store is a file of the current folder
    assert main(["serve", "--day", "2022-06-20"]) == 0
    ((app, kw),) = calls
    assert (kw["host"], kw["port"]) == ("127.0.0.1", 8000)
    assert (tmp_path / "scmarl-advice.sqlite").is_file()
    # Bound to this machine, it answers to this machine's names only (DNS rebinding).
    client = _client(app, base_url="http://127.0.0.1:8000")
    assert client.get("/api/field").status_code == 200
    assert client.get("/api/field", headers={"host": "evil.example"}).status_code == 400


def test_serve_refuses_a_bad_port(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["serve", "--port", "70000"])
    assert exc.value.code == 2 and "a port is 1 to 65535" in capsys.readouterr().err


def test_an_app_without_a_store_is_refused(tmp_path):
    from scmarl.advice.cli import field_setup

    args = _serve_args(tmp_path)
    Field.lethbridge().to_csv(tmp_path / "field.csv")
    with pytest.raises(ValueError, match="needs a store"):
        create_app(field_setup(args, store=False), inputs=lambda day: {})
    assert LOOPBACK_HOSTS[0] == "127.0.0.1"


def test_no_advice_today_is_a_clear_503(tmp_path):
    """A weather file that ends before today: the page says why, the form still works."""
    Field.lethbridge().to_csv(tmp_path / "field.csv")
    weather = tmp_path / "weather.csv"
    weather.write_text(
        "date,tavg_c,precip_mm,et0_mm\n"
        + "".join(f"2022-05-{d:02d},15.0,0.0,4.0\n" for d in range(1, 31))
    )
    args = _serve_args(tmp_path, "--weather", str(weather))
    client = _client(build_app(args, today=args.day))
    page = client.get("/")
    assert page.status_code == 503 and "id='advice-error'" in page.text
    assert "cannot advise 2022-06-20" in page.text and "<form" in page.text
    api = client.get("/api/advice")
    assert api.status_code == 503 and "cannot advise 2022-06-20" in api.json()["detail"]
    assert client.get("/figure.png").status_code == 503
    response = client.post("/readings", data={"day": "2022-06-20", "zone": "MZ1", "theta": "0.2"})
    assert response.status_code == 503  # stored, then the page again: still no advice
    assert "Stored 1 reading" in response.text
