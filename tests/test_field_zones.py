"""Tests of the many-zone fields: Field.synthetic, Field.from_csv / to_csv and mad_band."""

from __future__ import annotations

import math

import pytest

from scmarl.field import (
    CSV_OPTIONAL_COLUMNS,
    CSV_REQUIRED_COLUMNS,
    LETHBRIDGE_MAD,
    SYNTHETIC_ALPHA_LOG_STD,
    SYNTHETIC_KS_LOG_STD,
    SYNTHETIC_N_LOG_STD,
    SYNTHETIC_THETA_S_LOG_STD,
    SYNTHETIC_TRUNCATION,
    Field,
    mad_band,
)

ZERO_STD = dict(alpha_log_std=0, n_log_std=0, ks_log_std=0, theta_s_log_std=0)


# --------------------------------------------------------------------------- mad_band
def test_mad_band_reproduces_the_lethbridge_bands():
    for z in Field.lethbridge().zones:
        lo, hi = mad_band(z.nu_hi, z.theta_wp, LETHBRIDGE_MAD)
        assert lo == pytest.approx(z.nu_lo, abs=1e-12) and hi == z.nu_hi
    with pytest.raises(ValueError, match="mad"):
        mad_band(0.3, 0.1, mad=1.0)
    with pytest.raises(ValueError, match="below"):
        mad_band(0.1, 0.3)


# --------------------------------------------------------------------------- synthetic
def test_synthetic_is_deterministic_per_seed():
    a, b, c = Field.synthetic(24, 3), Field.synthetic(24, 3), Field.synthetic(24, 4)
    assert a == b
    assert a != c
    assert a.n_zones == 24 and len(set(a.zone_names)) == 24
    assert a.zone_names[0] == "Z01" and a.zone_names[-1] == "Z24"
    assert Field.synthetic(5, 3).zone_names == ("Z1", "Z2", "Z3", "Z4", "Z5")
    # The first zones of a larger field are not the smaller field's (zone names differ), but
    # their soils are: every zone's draws come in a fixed order.
    assert [z.soil for z in Field.synthetic(5, 3).zones] == [z.soil for z in a.zones[:5]]


def test_synthetic_variation_within_documented_ranges_and_bands():
    templates = Field.lethbridge().zones
    stds = {
        "alpha": SYNTHETIC_ALPHA_LOG_STD,
        "ks": SYNTHETIC_KS_LOG_STD,
        "theta_s": SYNTHETIC_THETA_S_LOG_STD,
    }
    used = set()
    f = Field.synthetic(200, 0)
    for z in f.zones:
        # The template is the Lethbridge soil with the same θr (MZ1/MZ2: 0.078, MZ3: 0.10).
        t = next(t for t in templates if t.soil.theta_r == z.soil.theta_r)
        used.add(t.soil.theta_r)
        for name, std in stds.items():
            ratio = getattr(z.soil, name) / getattr(t.soil, name)
            assert abs(math.log(ratio)) <= SYNTHETIC_TRUNCATION * std + 1e-12, name
        ratio = (z.soil.n - 1) / (t.soil.n - 1)
        assert abs(math.log(ratio)) <= SYNTHETIC_TRUNCATION * SYNTHETIC_N_LOG_STD + 1e-12
        assert (z.soil.l, z.soil.ss) == (t.soil.l, t.soil.ss)
        # Band: θ_fc and θ_wp at the template's heads, MAD 50 %.
        theta_fc = z.soil.theta(t.soil.head(t.nu_hi))
        theta_wp = z.soil.theta(t.soil.head(t.theta_wp))
        assert z.nu_hi == pytest.approx(theta_fc, abs=1e-12)
        assert z.theta_wp == pytest.approx(theta_wp, abs=1e-12)
        assert z.nu_lo == pytest.approx(theta_fc - 0.5 * (theta_fc - theta_wp), abs=1e-12)
        assert (z.u_min_mm, z.u_max_mm, z.initial_head) == (
            t.u_min_mm,
            t.u_max_mm,
            t.initial_head,
        )
    assert used == {0.078, 0.10}  # both Lethbridge soils occur
    # The parameters really vary (only draws clipped at the same bound coincide).
    assert len({z.soil.ks for z in f.zones}) > 180


def test_synthetic_without_variation_gives_the_templates():
    f = Field.synthetic(30, 1, **ZERO_STD)
    lethbridge = Field.lethbridge()
    for z in f.zones:
        t = next(t for t in lethbridge.zones if t.soil == z.soil)
        assert z.nu_lo == pytest.approx(t.nu_lo, abs=1e-9)
        assert z.nu_hi == pytest.approx(t.nu_hi, abs=1e-9)
        assert z.theta_wp == pytest.approx(t.theta_wp, abs=1e-9)


def test_synthetic_validation():
    with pytest.raises(ValueError, match="positive integer"):
        Field.synthetic(0)
    with pytest.raises(ValueError, match="alpha_log_std"):
        Field.synthetic(3, alpha_log_std=-0.1)


# --------------------------------------------------------------------------- CSV
def write(tmp_path, text: str, name: str = "field.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


HEADER = ",".join(CSV_REQUIRED_COLUMNS)
LOAM = "0.078,0.43,4.3,1.56,0.30,0.20,0.28,0.12"


def test_from_csv_good_file_with_optional_columns(tmp_path):
    path = write(
        tmp_path,
        "theta_r,theta_s,alpha,n,ks,nu_lo,nu_hi,theta_wp,name,u_max_mm,area,initial_head\n"
        "0.078,0.43,4.3,1.56,0.30,0.20,0.28,0.12,north,25.0,2.0,-1.2\n"
        "\n"
        " 0.10 , 0.39, 4.2, 1.40, 0.32, 0.23, 0.30, 0.16, south ,,,\n",
    )
    f = Field.from_csv(path)
    assert f.zone_names == ("north", "south")
    north, south = f.zones
    assert (north.u_max_mm, north.area, north.initial_head) == (25.0, 2.0, -1.2)
    assert south == Field.lethbridge().zones[2].__class__(
        "south", Field.lethbridge().zones[2].soil, nu_lo=0.23, nu_hi=0.30, theta_wp=0.16
    )
    assert f.area_weights.tolist() == pytest.approx([2 / 3, 1 / 3])


def test_csv_round_trip(tmp_path):
    f = Field.synthetic(7, 2)
    f.to_csv(tmp_path / "f.csv")
    assert Field.from_csv(tmp_path / "f.csv") == f
    header = (tmp_path / "f.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == CSV_REQUIRED_COLUMNS + CSV_OPTIONAL_COLUMNS


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", r"empty file"),
        (f"{HEADER}\n", r"no zone rows"),
        (
            "name,theta_r,theta_s,alpha,n,nu_lo,nu_hi,theta_wp\nz,0.078,0.43,4.3,1.56,0.2,0.28,0.12\n",
            r"line 1: missing column\(s\) 'ks'",
        ),
        (f"{HEADER},colour\nz,{LOAM},red\n", r"line 1: unknown column\(s\) 'colour'"),
        (f"{HEADER},ks\nz,{LOAM},0.3\n", r"line 1: duplicate column\(s\) 'ks'"),
        (
            f"{HEADER}\nz1,{LOAM}\nz2,0.078,0.43,abc,1.56,0.30,0.20,0.28,0.12\n",
            r"line 3, column 'alpha': 'abc' is not a number",
        ),
        (f"{HEADER}\nz1,0.078,0.43,4.3,,0.30,0.20,0.28,0.12\n", r"line 2, column 'n': empty"),
        (f"{HEADER}\nz1,0.078,0.43,4.3,nan,0.30,0.20,0.28,0.12\n", r"column 'n': 'nan' is not"),
        (
            f"{HEADER}\nz1,{LOAM}\nz2,0.078,0.43,4.3,0.9,0.30,0.20,0.28,0.12\n",
            r"line 3, column 'n': invalid zone 'z2': soil parameter n must be > 1",
        ),
        (
            f"{HEADER}\nz1,0.078,0.43,4.3,1.56,-0.3,0.20,0.28,0.12\n",
            r"line 2, column 'ks': invalid zone 'z1'",
        ),
        (
            f"{HEADER}\nz1,0.078,0.43,4.3,1.56,0.30,0.29,0.28,0.12\n",
            r"line 2, column 'nu_lo': invalid zone 'z1': .*must be below nu_hi",
        ),
        (
            f"{HEADER}\nz1,0.078,0.43,4.3,1.56,0.30,0.20,0.28,0.25\n",
            r"line 2, column 'theta_wp': invalid zone",
        ),
        (
            f"{HEADER},u_max_mm\nz1,{LOAM},-5\n",
            r"line 2, column 'u_min_mm/u_max_mm': invalid zone",
        ),
        (f"{HEADER}\nz1,{LOAM}\nz1,{LOAM}\n", r"line 3, column 'name': duplicate zone name"),
        (f"{HEADER}\n,{LOAM}\n", r"line 2, column 'name': empty zone name"),
        (f"{HEADER}\nz1,{LOAM},7\n", r"line 2: 10 values but 9 columns"),
    ],
)
def test_from_csv_bad_files_name_file_line_and_column(tmp_path, text, match):
    path = write(tmp_path, text, "bad.csv")
    with pytest.raises(ValueError, match=match) as err:
        Field.from_csv(path)
    assert str(path) in str(err.value)


def test_to_csv_rejects_what_the_format_cannot_hold(tmp_path):
    import dataclasses

    f = Field.lethbridge()
    profile = dataclasses.replace(f.zones[0], initial_head=(-1.0,) * f.grid.n_nodes)
    with pytest.raises(ValueError, match="per-node"):
        f.with_zones([profile]).to_csv(tmp_path / "x.csv")
