"""Regenerate the example field's data files (docs/tutorials/your_field_every_morning.md).

The files are what a field of three zones would give its grower by the morning of 20 June 2025:

* ``field.csv``: three zones on loam, sandy loam and silt loam (Carsel & Parrish 1988 soils;
  field capacity θ(−0.5 m) and wilting point θ(−15 m), the heads that give the Lethbridge
  preset's band for its loam, and MAD 50 %);
* ``weather.csv``: observed daily weather, 1 May – 20 June (a season drawn from scmarl's
  weather generator, seed 7, rounded as a station reports it);
* ``sensors.csv``: one probe per zone, read at 06:30 (some mornings also at 07:15; a few
  mornings missing) — the soil of a simulated field irrigated by the MAD rule, plus sensor
  noise, to 4 decimals;
* ``irrigation.csv``: what was applied on that simulated field;
* ``forecast.csv``: a 7-day forecast issued on 20 June.

Run from the repository root: ``python examples/own_field/make_example_data.py [OUT_DIR]``
(default: this folder). The output is the same on every run.
"""

from __future__ import annotations

import csv
import sys
from datetime import date, timedelta
from pathlib import Path

import numpy as np
import torch

from scmarl.evaluation.season import SeasonRunner
from scmarl.field import Field, Zone, mad_band
from scmarl.physics.hydraulics import VanGenuchten
from scmarl.schedulers import TriggeredScheduler
from scmarl.settings.season import SeasonConfig
from scmarl.weather.generator import WeatherGenerator
from scmarl.weather.series import WeatherSeries

#: Heads [m] of field capacity and of the wilting point of the example's bands.
FIELD_CAPACITY_HEAD, WILTING_HEAD = -0.5, -15.0
#: The tutorial's "today".
TODAY = date(2025, 6, 20)
#: Seed of the generated season and of the simulated field's noise.
SEED = 7
#: Mornings without any reading (the probe's battery, a radio outage).
MISSING_MORNINGS = (date(2025, 5, 29), date(2025, 6, 8), date(2025, 6, 9))
#: Mornings with a second reading (07:15) of the middle zone.
SECOND_READINGS = (date(2025, 6, 1), date(2025, 6, 15), date(2025, 6, 19))


def example_field() -> Field:
    soils = {
        "north": VanGenuchten(theta_r=0.078, theta_s=0.43, alpha=3.6, n=1.56, ks=0.2496),
        "middle": VanGenuchten(theta_r=0.065, theta_s=0.41, alpha=7.5, n=1.89, ks=1.061),
        "south": VanGenuchten(theta_r=0.067, theta_s=0.45, alpha=2.0, n=1.41, ks=0.108),
    }
    zones = []
    for (name, soil), area in zip(soils.items(), (1.5, 1.0, 2.0), strict=True):
        fc, wp = float(soil.theta(FIELD_CAPACITY_HEAD)), float(soil.theta(WILTING_HEAD))
        lo, hi = mad_band(fc, wp, 0.5)
        zones.append(
            Zone(
                name,
                soil,
                nu_lo=round(lo, 3),
                nu_hi=round(hi, 3),
                theta_wp=round(wp, 3),
                area=area,
                initial_head=-2.0,
            )
        )
    return Field(zones=tuple(zones))


def example_weather() -> WeatherSeries:
    g = WeatherGenerator().sample(1, torch.Generator().manual_seed(SEED))
    return WeatherSeries.from_arrays(
        date(TODAY.year, 5, 1),
        np.round(g.tavg_c[0].numpy(), 1),
        np.round(g.precip_mm[0].numpy(), 1),
        np.round(g.et0_mm[0].numpy(), 2),
        station="example",
        source="scmarl WeatherGenerator(seed=7)",
    )


def write_csv(path: Path, header, rows) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    field = example_field()
    field.to_csv(out / "field.csv")
    weather = example_weather()
    last = weather.index_of(TODAY)
    write_csv(
        out / "weather.csv",
        ("date", "tavg_c", "precip_mm", "et0_mm"),
        [
            (d.isoformat(), f"{t:.1f}", f"{p:.1f}", f"{e:.2f}")
            for d, t, p, e in zip(
                weather.dates[: last + 1],
                weather.tavg_c,
                weather.precip_mm,
                weather.et0_mm,
                strict=False,
            )
        ],
    )
    # The simulated field up to yesterday: its readings date the next morning.
    n_days = (TODAY - date(TODAY.year, 5, 15)).days
    cfg = SeasonConfig(n_days=n_days, progress=False)
    res = SeasonRunner(field, weather, cfg).run(TriggeredScheduler(), seed=SEED)
    rng = np.random.default_rng(SEED)
    rows = []
    for t, d in enumerate(res.dates):
        morning = d + timedelta(days=1)
        if morning in MISSING_MORNINGS:
            continue
        for i, z in enumerate(field.zone_names):
            rows.append((morning.isoformat(), "06:30", z, f"{res.sensor[t, i]:.4f}"))
            if z == "middle" and morning in SECOND_READINGS:
                second = res.sensor[t, i] + rng.normal(0.0, 0.0008)
                rows.append((morning.isoformat(), "07:15", z, f"{second:.4f}"))
    write_csv(out / "sensors.csv", ("date", "time", "zone", "theta"), rows)
    write_csv(
        out / "irrigation.csv",
        ("date", "zone", "amount_mm"),
        [
            (d.isoformat(), z, f"{res.irrigation_mm[t, i]:.1f}")
            for t, d in enumerate(res.dates)
            if res.decision[t]
            for i, z in enumerate(field.zone_names)
        ],
    )
    i0 = weather.index_of(TODAY)
    rows = []
    for lead in range(7):
        k = i0 + lead
        noise = 1.0 + 0.1 * lead * rng.standard_normal()
        rows.append(
            (
                TODAY.isoformat(),
                lead,
                f"{max(weather.et0_mm[k] * noise, 0.0):.2f}",
                f"{max(weather.precip_mm[k] * noise, 0.0):.1f}",
                f"{weather.tavg_c[k]:.1f}",
            )
        )
    write_csv(
        out / "forecast.csv", ("issue_date", "lead_day", "et0_mm", "precip_mm", "tavg_c"), rows
    )
    print(f"example data written to {out}/ ({res.decision.sum()} irrigation days so far)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent)
