"""The HTML of ``scmarl serve``'s field page (no web framework here: text from plain data).

One page, usable without JavaScript and without the internet: the style sheet is inline (the
server's Content-Security-Policy allows exactly its hash, :data:`STYLE_HASH`), the chart is a
PNG drawn on the server (``figure.png``), and no font, script or style is fetched from
anywhere. Every string that comes from outside the code (zone and field names from the field
file, the scheduler's label, the advice's sentences, error messages that quote posted values,
the values refilled into the form) goes through :func:`html.escape`.
"""

from __future__ import annotations

import base64
import hashlib
import html
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import date
from typing import Any

__all__ = ["STYLE", "STYLE_HASH", "PageView", "message_page", "render_page"]

#: The page's style sheet (inline; no external font or file).
STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;
max-width:1060px;padding:0 1rem 2rem;color:#1b1b1b;background:#fafaf7;line-height:1.4}
header{border-bottom:2px solid #2e7d32;margin-bottom:1rem}
h1{margin:.8rem 0 .2rem;font-size:1.6rem}h2{font-size:1.15rem;margin:1.4rem 0 .5rem}
.meta{color:#555;font-size:.9rem;margin:.2rem 0 .6rem}
.decision{font-size:1.3rem;font-weight:600;padding:.6rem .8rem;border-radius:6px;margin:.4rem 0}
.irrigate{background:#e3f2fd;border-left:6px solid #1565c0}
.dry{background:#f1f8e9;border-left:6px solid #558b2f}
.notice{padding:.5rem .8rem;border-radius:6px;margin:.6rem 0}
.ok{background:#e8f5e9;border:1px solid #81c784}
.error{background:#ffebee;border:1px solid #e57373;color:#8e0000;font-weight:600}
table{border-collapse:collapse;margin:.3rem 0;font-size:.95rem}
th,td{border-bottom:1px solid #ddd;padding:.25rem .7rem;text-align:left}
th{background:#eef2ea}td.num{text-align:right;font-variant-numeric:tabular-nums}
img{max-width:100%;height:auto;border:1px solid #ddd;background:#fff}
form{display:flex;flex-wrap:wrap;gap:.6rem 1rem;align-items:end}
label{display:flex;flex-direction:column;font-size:.9rem}
input,select,button{font:inherit;padding:.25rem .4rem}
button{background:#2e7d32;color:#fff;border:0;border-radius:4px;padding:.4rem 1rem}
footer{margin-top:2rem;color:#666;font-size:.85rem}code{font-size:.85rem}
"""
#: The CSP source of :data:`STYLE` (``style-src 'sha256-...'``).
STYLE_HASH = "sha256-" + base64.b64encode(hashlib.sha256(STYLE.encode()).digest()).decode()


def esc(value: Any) -> str:
    """``str(value)`` escaped for HTML text and attribute values.

    Examples:
        >>> esc('<b>"MZ1" & co</b>')
        '&lt;b&gt;&quot;MZ1&quot; &amp; co&lt;/b&gt;'
    """
    return html.escape(str(value), quote=True)


@dataclass(frozen=True)
class PageView:
    """What the field page shows.

    Attributes:
        field_name: the field's label.
        zone_names: its zones.
        band_lo, band_hi: each zone's target band [m³/m³].
        today: the server's today.
        scheduler: the scheduler's label.
        store: the store file, as shown (the name only).
        advice: today's advice (an :class:`~scmarl.advice.advisor.Advice`), or ``None`` when it
            could not be computed (``advice_error`` says why).
        advice_error: why there is no advice.
        season: :meth:`~scmarl.advice.report.SeasonSoFar.totals` of the stored days, or
            ``None`` (no day stored yet).
        readings: the latest posted readings (newest first), as
            :class:`~scmarl.advice.store.Reading`.
        n_readings: how many readings the store holds for the field.
        notice: a message after a post that worked.
        error: a message after a post that was refused (shown above the form).
        form: the values to refill the form with (after a refused post).
        max_body_bytes: the upload limit (shown in the API note).
    """

    field_name: str
    zone_names: Sequence[str]
    band_lo: Sequence[float]
    band_hi: Sequence[float]
    today: date
    scheduler: str
    store: str = ""
    advice: Any = None
    advice_error: str | None = None
    season: Mapping[str, Any] | None = None
    readings: Sequence[Any] = ()
    n_readings: int = 0
    notice: str | None = None
    error: str | None = None
    form: Mapping[str, str] = field(default_factory=dict)
    max_body_bytes: int = 0


def _leaves_band(advice: Any, i: int) -> str:
    """When zone ``i`` first falls below its band's floor in the projection without water."""
    p = advice.projection
    lo = float(advice.band_lo[i])
    for k, row in enumerate(p.without_advice.tolist()):
        if row[i] < lo:
            return "today" if k == 0 else f"in {k} day{'s' if k > 1 else ''} ({p.dates[k]:%d %b})"
    return f"not within {len(p.dates)} days"


def _zones_table(view: PageView) -> str:
    a = view.advice
    head = ["zone", "band θ_RZ"]
    if a is not None:
        head += ["θ_RZ this morning", "today's advice", "leaves the band without water"]
    rows = []
    for i, z in enumerate(view.zone_names):
        cells = [
            f"<th scope='row'>{esc(z)}</th>",
            f"<td class='num'>{view.band_lo[i]:.3f}–{view.band_hi[i]:.3f}</td>",
        ]
        if a is not None:
            cells += [
                f"<td class='num'>{float(a.theta_rz[i]):.3f} ± {float(a.theta_rz_std[i]):.3f}</td>",
                f"<td class='num'>{float(a.amounts_mm[i]):.1f} mm</td>",
                f"<td>{esc(_leaves_band(a, i))}</td>",
            ]
        rows.append("<tr>" + "".join(cells) + "</tr>")
    th = "".join(f"<th scope='col'>{esc(h)}</th>" for h in head)
    return (
        f"<table id='zone-table'><thead><tr>{th}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
    )


def _recommendation(view: PageView) -> str:
    a = view.advice
    if a is None:
        return (
            "<p class='notice error' id='advice-error' role='alert'>No advice for "
            f"{view.today}: {esc(view.advice_error or 'unknown error')}</p>"
        )
    kind = "irrigate" if a.irrigate else "dry"
    first = a.reasons[0] if a.reasons else ("Irrigate today." if a.irrigate else "No irrigation.")
    more = "".join(f"<li>{esc(r)}</li>" for r in a.reasons[1:])
    version = (
        f"advice version {a.version} of {a.day}" if a.version is not None else f"advice of {a.day}"
    )
    w = a.warm_up
    return (
        f"<p class='decision {kind}' id='decision'>{esc(first)}</p>"
        f"<ul id='reasons'>{more}</ul>"
        f"<p class='meta'>{esc(version)}; the estimate uses {w.reading_days} day(s) with "
        f"readings since {w.season_start}; today's weather: rain "
        f"{float(a.weather['rain_mm']):.1f} mm, ET0 {float(a.weather['et0_mm']):.2f} mm.</p>"
    )


def _season(view: PageView) -> str:
    s = view.season
    if not s:
        return "<p id='season-empty'>No day is stored yet.</p>"
    head = "".join(
        f"<th scope='col'>{h}</th>"
        for h in ("zone", "water advised", "days below the band", "days above the band")
    )
    rows = "".join(
        f"<tr><th scope='row'>{esc(z)}</th>"
        f"<td class='num'>{float(s['water_mm'][z]):.1f} mm</td>"
        f"<td class='num'>{int(s['days_below_band'][z])}</td>"
        f"<td class='num'>{int(s['days_above_band'][z])}</td></tr>"
        for z in view.zone_names
    )
    return (
        f"<p id='season-summary'>{int(s['days'])} day(s) advised, {int(s['events'])} "
        f"irrigation event(s).</p><table id='season-table'><thead><tr>{head}</tr></thead>"
        f"<tbody>{rows}</tbody></table>"
    )


def _form(view: PageView) -> str:
    f = view.form
    day = f.get("day", view.today.isoformat())
    options = "".join(
        f"<option value='{esc(z)}'{' selected' if f.get('zone') == z else ''}>{esc(z)}</option>"
        for z in view.zone_names
    )
    error = (
        f"<p class='notice error' id='form-error' role='alert'>Not stored: {esc(view.error)}</p>"
        if view.error
        else ""
    )
    return (
        f"{error}<form method='post' action='readings' id='reading-form'>"
        f"<label>day<input type='date' name='day' id='day' value='{esc(day)}' "
        f"max='{view.today.isoformat()}' required></label>"
        f"<label>zone<select name='zone' id='zone'>{options}</select></label>"
        f"<label>θ [m³/m³]<input type='number' name='theta' id='theta' step='any' min='0' "
        f"max='1' value='{esc(f.get('theta', ''))}' required></label>"
        f"<label>time (optional)<input type='time' name='time' id='time' "
        f"value='{esc(f.get('time', ''))}'></label>"
        "<button type='submit' id='submit'>Post the reading</button></form>"
    )


def _readings(view: PageView) -> str:
    if not view.readings:
        return "<p>No reading posted yet.</p>"
    rows = "".join(
        f"<tr><td>{r.day}</td><td>{esc(r.time or '')}</td><th scope='row'>{esc(r.zone)}</th>"
        f"<td class='num'>{r.theta:.3f}</td><td>{esc(r.source)}</td></tr>"
        for r in view.readings
    )
    head = "".join(f"<th scope='col'>{h}</th>" for h in ("day", "time", "zone", "θ", "source"))
    return (
        f"<p class='meta'>{view.n_readings} reading(s) stored; the latest:</p>"
        f"<table id='readings-table'><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"
    )


def _document(title: str, body: str) -> str:
    return (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{esc(title)}</title><style>{STYLE}</style></head><body>{body}</body></html>"
    )


def render_page(view: PageView) -> str:
    """The field page.

    Examples:
        >>> page = render_page(PageView("north <1>", ["A&B"], [0.2], [0.3], date(2022, 6, 20),
        ...                             "triggered", advice_error="no weather"))
        >>> "north &lt;1&gt;" in page and "A&amp;B" in page and "<1>" not in page
        True
    """
    a = view.advice
    notice = (
        f"<p class='notice ok' id='notice' role='status'>{esc(view.notice)}</p>"
        if view.notice
        else ""
    )
    chart = (
        "<img id='figure' src='figure.png' alt='θ_RZ of each zone so "
        "far and over the next days, with and without today&#39;s advice, against its band; "
        "and the estimated θ profile'>"
        if a is not None
        else "<p>No chart without today's advice.</p>"
    )
    days = len(a.projection.dates) if a is not None else 0
    limit = view.max_body_bytes // 1024
    body = (
        f"<header><h1>Field {esc(view.field_name)}</h1><p class='meta'>"
        f"<span id='today'>{view.today:%A %d %B %Y}</span> · scheduler {esc(view.scheduler)} · "
        f"{len(view.zone_names)} zones · store {esc(view.store)}</p></header>{notice}"
        f"<section id='recommendation'><h2>Today's recommendation</h2>{_recommendation(view)}"
        f"</section><section id='zones'><h2>Zones</h2>{_zones_table(view)}</section>"
        f"<section id='chart'><h2>θ_RZ so far and the next {days} days against the band</h2>"
        f"{chart}</section>"
        f"<section id='season'><h2>The season so far</h2>{_season(view)}</section>"
        f"<section id='post'><h2>Post a reading</h2>{_form(view)}</section>"
        f"<section id='readings'><h2>Readings</h2>{_readings(view)}</section>"
        "<footer>JSON API: <code>GET api/field</code>, <code>GET api/advice</code>, "
        "<code>GET api/season</code>, <code>GET api/readings</code>, <code>POST api/readings"
        '</code> with <code>{"readings": [{"day": "YYYY-MM-DD", "zone": ..., "theta": ..., '
        f'"time": "HH:MM"}}]}}</code> (bodies up to {limit} KiB).</footer>'
    )
    return _document(f"{view.field_name} — scmarl", body)


def message_page(title: str, message: str) -> str:
    """A page with one message and a link back to the field page (e.g. an upload too large).

    Examples:
        >>> "&lt;x&gt;" in message_page("Too large", "<x>")
        True
    """
    return _document(
        title,
        f"<h1>{esc(title)}</h1><p class='notice error' role='alert'>{esc(message)}</p>"
        "<p><a href='./'>Back to the field page</a></p>",
    )
