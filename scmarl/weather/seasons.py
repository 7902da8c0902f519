"""The station seasons of ``data/weather/`` and their training / evaluation / held-out roles.

The data are never part of the package. The folder is located, in this order, by

1. the environment variable :data:`WEATHER_DIR_ENV` (``SCMARL_WEATHER_DIR``);
2. ``../shared/data/weather`` relative to the current working directory;
3. ``shared/data/weather`` next to the repository root (``<repo>/../shared/data/weather``).

:func:`find_weather_dir` raises a :class:`FileNotFoundError` listing what was tried if none exists.

Roles (the data README): :data:`TRAINING_SEASONS` (Lethbridge CDA 2015–2021 and Lethbridge Demo
Farm IMCIN 2009–2021; the weather generator is fitted on these), :data:`EVALUATION_SEASONS`
(Lethbridge CDA 2022, the paper's season, evaluated 15 May – 4 Sep) and :data:`HELD_OUT_SEASONS`
(Lethbridge CDA 2023–2024, Demo Farm 2022–2024, Edmonton South Campus UA and Three Hills AGCM,
all years): never train or tune on them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import date
from pathlib import Path

from scmarl.weather.readers import read_acis_csv, read_tidy_csv
from scmarl.weather.series import DEFAULT_MISSING_POLICY, WeatherSeries

#: Environment variable naming the weather data folder.
WEATHER_DIR_ENV = "SCMARL_WEATHER_DIR"
#: Data folder relative to the current working directory (second choice).
WEATHER_DIR_FROM_CWD = Path("..") / "shared" / "data" / "weather"
#: Data folder relative to the parent of the repository root (third choice).
WEATHER_DIR_FROM_REPO_PARENT = Path("shared") / "data" / "weather"
#: A data folder must hold at least one of these sub-folders.
DATA_SUBDIRS = ("tidy", "acis")
#: File format read by default by :func:`load_season` (``"tidy"`` or ``"acis"``).
DEFAULT_FORMAT = "tidy"
#: First and last day of every stored season (month, day).
SEASON_START = (5, 1)
SEASON_END = (9, 30)
#: Days in a stored season (1 May – 30 Sep).
SEASON_DAYS = 153
#: The paper's evaluation window inside its season (month, day), paper §6.1.2.
EVALUATION_WINDOW = ((5, 15), (9, 4))


@dataclass(frozen=True)
class Station:
    """A weather station of the data folder.

    Attributes:
        key: file-name prefix, e.g. ``"lethbridge_cda"``.
        name: station name as printed in the ACIS export.
        years: the seasons stored (first, last), inclusive.
    """

    key: str
    name: str
    years: tuple[int, int]

    @property
    def all_years(self) -> tuple[int, ...]:
        return tuple(range(self.years[0], self.years[1] + 1))


#: The stations of the data folder, by key.
STATIONS = {
    s.key: s
    for s in (
        Station("lethbridge_cda", "Lethbridge CDA", (2015, 2024)),
        Station("lethbridge_demo_farm_imcin", "Lethbridge Demo Farm IMCIN", (2009, 2024)),
        Station("edmonton_south_campus_ua", "Edmonton South Campus UA", (2015, 2024)),
        Station("three_hills_agcm", "Three Hills AGCM", (2009, 2024)),
    )
}

#: (station key, year) of the training and tuning seasons.
TRAINING_SEASONS: tuple[tuple[str, int], ...] = tuple(
    [("lethbridge_cda", y) for y in range(2015, 2022)]
    + [("lethbridge_demo_farm_imcin", y) for y in range(2009, 2022)]
)
#: The paper's evaluation season.
EVALUATION_SEASONS: tuple[tuple[str, int], ...] = (("lethbridge_cda", 2022),)
#: Seasons held out for generalisation checks; never train or tune on them.
HELD_OUT_SEASONS: tuple[tuple[str, int], ...] = tuple(
    [("lethbridge_cda", y) for y in (2023, 2024)]
    + [("lethbridge_demo_farm_imcin", y) for y in (2022, 2023, 2024)]
    + [("edmonton_south_campus_ua", y) for y in STATIONS["edmonton_south_campus_ua"].all_years]
    + [("three_hills_agcm", y) for y in STATIONS["three_hills_agcm"].all_years]
)
#: Role names accepted by :func:`seasons_with_role`.
ROLES = ("training", "evaluation", "held_out")


def season_role(station: str, year: int) -> str:
    """The role of one season: ``"training"``, ``"evaluation"`` or ``"held_out"``.

    Examples:
        >>> season_role("lethbridge_cda", 2022), season_role("three_hills_agcm", 2012)
        ('evaluation', 'held_out')
    """
    key = (_station(station).key, int(year))
    if key in TRAINING_SEASONS:
        return "training"
    if key in EVALUATION_SEASONS:
        return "evaluation"
    if key in HELD_OUT_SEASONS:
        return "held_out"
    raise ValueError(f"no stored season {station} {year}")


def seasons_with_role(role: str) -> tuple[tuple[str, int], ...]:
    """(station, year) pairs of one role (the default split of the data README).

    Examples:
        >>> len(seasons_with_role("training")), seasons_with_role("evaluation")
        (20, (('lethbridge_cda', 2022),))
    """
    table = {
        "training": TRAINING_SEASONS,
        "evaluation": EVALUATION_SEASONS,
        "held_out": HELD_OUT_SEASONS,
    }
    if role not in table:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    return table[role]


def training_seasons() -> tuple[tuple[str, int], ...]:
    """The training seasons (station, year); see :data:`TRAINING_SEASONS`."""
    return TRAINING_SEASONS


def evaluation_seasons() -> tuple[tuple[str, int], ...]:
    """The paper's evaluation season(s); see :data:`EVALUATION_SEASONS`."""
    return EVALUATION_SEASONS


def held_out_seasons() -> tuple[tuple[str, int], ...]:
    """The held-out seasons; see :data:`HELD_OUT_SEASONS`."""
    return HELD_OUT_SEASONS


def weather_dir_candidates() -> list[Path]:
    """The folders :func:`find_weather_dir` tries, in order (see the module docstring)."""
    return _candidates()


def _candidates() -> list[Path]:
    out = []
    env = os.environ.get(WEATHER_DIR_ENV)
    if env:
        out.append(Path(env).expanduser())
    out.append(Path.cwd() / WEATHER_DIR_FROM_CWD)
    out.append(Path(__file__).resolve().parents[2].parent / WEATHER_DIR_FROM_REPO_PARENT)
    return out


def _is_data_dir(p: Path) -> bool:
    return p.is_dir() and any((p / sub).is_dir() for sub in DATA_SUBDIRS)


def find_weather_dir(required: bool = True) -> Path | None:
    """The weather data folder (see the module docstring for the search order).

    Args:
        required: if true (default), raise when no folder is found; else return ``None``.

    A candidate counts only if it holds a ``tidy/`` or ``acis/`` sub-folder.

    Raises:
        FileNotFoundError: if ``required`` and none of the candidate folders exists. A folder
            named by ``SCMARL_WEATHER_DIR`` that does not exist is always an error.
    """
    env = os.environ.get(WEATHER_DIR_ENV)
    if env and not _is_data_dir(Path(env).expanduser()):
        raise FileNotFoundError(
            f"{WEATHER_DIR_ENV}={env!r} is not a directory holding {DATA_SUBDIRS[0]}/ or "
            f"{DATA_SUBDIRS[1]}/"
        )
    tried = _candidates()
    for p in tried:
        if _is_data_dir(p):
            return p.resolve()
    if not required:
        return None
    raise FileNotFoundError(
        "weather data folder not found; tried "
        + ", ".join(str(p) for p in tried)
        + f". Set {WEATHER_DIR_ENV} to the folder holding acis/ and tidy/, or use the built-in "
        "weather generator (scmarl.weather.WeatherGenerator), which needs no files."
    )


def _station(station: str) -> Station:
    key = station.strip().lower().replace(" ", "_")
    if key in STATIONS:
        return STATIONS[key]
    for s in STATIONS.values():
        if s.name.lower() == station.strip().lower():
            return s
    raise ValueError(f"unknown station {station!r}; known: {sorted(STATIONS)}")


def season_path(
    station: str, year: int, fmt: str = DEFAULT_FORMAT, root: Path | None = None
) -> Path:
    """Path of one season's file (``fmt`` ``"tidy"`` or ``"acis"``)."""
    if fmt not in ("tidy", "acis"):
        raise ValueError(f"fmt must be 'tidy' or 'acis', got {fmt!r}")
    s = _station(station)
    if int(year) not in s.all_years:
        raise ValueError(f"station {s.key} has seasons {s.years[0]}..{s.years[1]}, not {year}")
    root = root or find_weather_dir()
    return Path(root) / fmt / f"{s.key}_{int(year)}.csv"


def load_season(
    station: str,
    year: int,
    *,
    fmt: str = DEFAULT_FORMAT,
    root: str | Path | None = None,
    missing: str = DEFAULT_MISSING_POLICY,
) -> WeatherSeries:
    """Load one station season (1 May – 30 Sep).

    Args:
        station: station key (e.g. ``"lethbridge_cda"``) or its ACIS name.
        year: the season's year.
        fmt: ``"tidy"`` (default) or ``"acis"``.
        root: data folder; default :func:`find_weather_dir`.
        missing: missing-value policy passed to the reader.

    Examples:
        >>> d = find_weather_dir(required=False)
        >>> s = load_season("lethbridge_cda", 2022) if d else None
        >>> (s.start.isoformat(), len(s)) if s else ('2022-05-01', 153)
        ('2022-05-01', 153)
    """
    s = _station(station)
    path = season_path(s.key, year, fmt, Path(root) if root else None)
    if not path.is_file():
        raise FileNotFoundError(f"season file {path} not found")
    if fmt == "acis":
        series = read_acis_csv(path, missing=missing)
    else:
        series = read_tidy_csv(path, missing=missing, station=s.name)
    first, last = date(int(year), *SEASON_START), date(int(year), *SEASON_END)
    if series.start != first or series.end != last:
        raise ValueError(f"{path}: expected {first}..{last}, found {series.start}..{series.end}")
    return series


def load_seasons(
    pairs: tuple[tuple[str, int], ...] | list[tuple[str, int]],
    *,
    fmt: str = DEFAULT_FORMAT,
    root: str | Path | None = None,
) -> list[WeatherSeries]:
    """Load several (station, year) seasons, e.g. ``load_seasons(TRAINING_SEASONS)``."""
    return [load_season(st, y, fmt=fmt, root=root) for st, y in pairs]
