"""Write ``corpus.json``: user mistakes every ``scmarl`` command must answer with one line.

Each case is a command line and the files it reads (made in an empty folder before the run;
``{field}``, ``{weather}``, ``{sensors}``, ``{forecast}``, ``{irrigation}`` name the example
field's good files, which a case may replace). ``tests/test_bad_input_corpus.py`` runs every
case; run this script again after adding cases (``python tests/data/bad_inputs/make_corpus.py``).
"""

from __future__ import annotations

import base64
import json
import pickle
from pathlib import Path

HERE = Path(__file__).parent
EXAMPLE = HERE.parents[2] / "examples" / "own_field"
FIELD_HEADER = (
    "name,theta_r,theta_s,alpha,n,ks,nu_lo,nu_hi,theta_wp,area,u_min_mm,u_max_mm,initial_head"
)
GOOD_ZONE = "north,0.078,0.43,3.6,1.56,0.2496,0.209,0.302,0.116,1.5,3.888,31.84,-2.0"


class Evil:
    """A pickle that would run a command when loaded."""

    def __reduce__(self):
        import os

        return (os.system, ("echo pwned > pwned.txt",))


def zone(**change: str) -> str:
    """The example's north zone with some columns changed."""
    cols = FIELD_HEADER.split(",")
    vals = GOOD_ZONE.split(",")
    for k, v in change.items():
        vals[cols.index(k)] = v
    return f"{FIELD_HEADER}\n{','.join(vals)}\n"


def cases() -> list[dict]:
    out: list[dict] = []

    def add(case_id: str, argv: list[str], files: dict[str, str] | None = None, **kw) -> None:
        out.append({"id": case_id, "argv": argv, "files": files or {}, **kw})

    ev = ["evaluate", "--scheduler", "triggered", "--days", "3", "--out", "out"]
    tr = ["train", "--config", "tiny.json", "--out", "out"]
    tiny = json.dumps(
        {
            "episodes": 2,
            "num_envs": 2,
            "episode_days": 2,
            "steps_per_day": 4,
            "optimization_steps": 1,
            "logger": "none",
            "progress": False,
        }
    )
    # Fields the zone check must refuse (the solver could not run them).
    for name, change in {
        "n-barely-above-1": {"n": "1.0000001"},
        "n-1e6": {"n": "1e6"},
        "ks-1e12": {"ks": "1e12"},
        "ks-0": {"ks": "0"},
        "alpha-0.001": {"alpha": "0.001"},
        "head-minus-1e9": {"initial_head": "-1e9"},
        "head-minus-1e4": {"initial_head": "-1e4"},
        "head-positive": {"initial_head": "0.5"},
        "theta-wp-below-dry-end": {"theta_wp": "0.0781"},
        "theta-s-below-theta-r": {"theta_s": "0.05"},
        "band-inverted": {"nu_lo": "0.31"},
        "n-nan": {"n": "nan"},
        "ks-inf": {"ks": "inf"},
        "area-negative": {"area": "-1"},
        "u-max-below-u-min": {"u_max_mm": "1"},
        "n-text": {"n": "one point five"},
        "empty-cell": {"ks": ""},
    }.items():
        add(f"field-{name}", [*ev, "--field-csv", "f.csv"], {"f.csv": zone(**change)})
        add(
            f"train-field-{name}",
            [*tr, "--field-csv", "f.csv"],
            {"f.csv": zone(**change), "tiny.json": tiny},
        )
    add("field-empty", [*ev, "--field-csv", "f.csv"], {"f.csv": ""})
    add("field-header-only", [*ev, "--field-csv", "f.csv"], {"f.csv": FIELD_HEADER + "\n"})
    add("field-duplicate-name", [*ev, "--field-csv", "f.csv"], {"f.csv": zone() + GOOD_ZONE + "\n"})
    add(
        "field-binary",
        [*ev, "--field-csv", "f.csv"],
        {"f.csv": "b64:" + base64.b64encode(bytes(range(256))).decode()},
    )
    add("field-missing-file", [*ev, "--field-csv", "nope.csv"])
    add("field-is-a-folder", [*ev, "--field-csv", "."])

    # --config JSON of the wrong types or shapes.
    for name, text in {
        "resume-string": '{"resume": "false"}',
        "episodes-bool": '{"episodes": true}',
        "lr-string": '{"lr": "1e-3"}',
        "lr-nan": '{"lr": NaN}',
        "lr-huge-exponent": '{"lr": 1e400}',
        "episodes-float": '{"episodes": 2.5}',
        "hidden-string": '{"hidden": "64"}',
        "hidden-zero": '{"hidden": [0]}',
        "env-kwargs-number": '{"env_kwargs": 5}',
        "env-kwargs-unknown": '{"env_kwargs": {"no_such_field": 1}}',
        "unknown-field": '{"no_such_field": 1}',
        "num-threads-huge": '{"num_threads": 100000}',
        "not-an-object": "[1, 2]",
        "not-json": "episodes = 3",
        "deeply-nested": "[" * 20000 + "]" * 20000,
        "big-int": '{"episodes": ' + "9" * 5000 + "}",
        "seed-negative": '{"seed": -1}',
        "seed-past-2-63": '{"seed": 9223372036854775808}',
        "gamma-above-1": '{"gamma": 1.5}',
        "device-unknown": '{"device": "tpu"}',
        "process-noise-1e6": '{"env_kwargs": {"process_noise_std": 1e6}}',
        "output-noise-1e6": '{"env_kwargs": {"output_noise_std": 1e6}}',
        "forecast-days-negative": '{"env_kwargs": {"forecast_days": -1}}',
        "coordinator-inputs-unknown": '{"env_kwargs": {"coordinator_inputs": "everything"}}',
        "observation-unknown": '{"env_kwargs": {"observation": "oracle"}}',
    }.items():
        add(f"config-{name}", ["train", "--config", "c.json", "--out", "out"], {"c.json": text})

    # Flags.
    add("seed-minus-1", ["train", "--seed", "-1", "--out", "out"])
    add("seed-2-63", ["train", "--seed", str(2**63), "--out", "out"])
    add("seeds-reversed", ["train", "--seeds", "5-1", "--out", "out"])
    add("seeds-too-many", ["train", "--seeds", "0-100000000000", "--out", "out"])
    add("episodes-1e23", ["train", "--episodes", str(10**23), "--out", "out"])
    add("episodes-float-text", ["train", "--episodes", "1e23", "--out", "out"])
    add("num-envs-1e7", ["train", "--num-envs", "10000000", "--out", "out"])
    add("num-envs-0", ["train", "--num-envs", "0", "--out", "out"])
    add("threads-0", ["--threads", "0", "evaluate", "--out", "out"])
    add("threads-100000", ["--threads", "100000", "evaluate", "--out", "out"])
    add("days-0", ["evaluate", "--days", "0", "--out", "out"])
    add("days-negative", ["evaluate", "--days", "-5", "--out", "out"])
    add(
        "theta-offset-1", [*ev, "--initial-estimate", "theta_offset", "--initial-theta-offset", "1"]
    )
    add("season-start-13-40", [*ev, "--start", "13-40"])
    add("device-cuda-7", [*ev, "--device", "cuda:7"])
    add("device-bogus", [*ev, "--device", "bogus"])
    add("field-zones-2-31", ["train", "--field-zones", "2147483648", "--out", "out"])
    add("name-escapes", ["train", "--name", "../../escaped", "--out", "out"])
    add("name-absolute", ["train", "--name", "/tmp/escaped", "--out", "out"])
    add("out-is-a-file", ["train", "--out", "taken"], {"taken": "a file"})
    add("evaluate-out-is-a-file", ["evaluate", "--out", "taken"], {"taken": "a file"})
    add("reproduce-out-read-only", ["reproduce", "--out", "/sys/kernel/scmarl_out"])
    add("reproduce-out-is-a-file", ["reproduce", "--out", "taken"], {"taken": "a file"})
    add("reproduce-seeds-100000", ["reproduce", "--seeds", "100000", "--out", "out"])
    add("sweep-seeds-0-999", ["sweep", "--seeds", "0-999", "--workers", "1", "--out", "out"])
    add("sweep-set-lr-nan", ["sweep", "--set", "lr=nan", "--out", "out", "--dry-run"])
    add("unknown-scheduler", ["evaluate", "--scheduler", "magic", "--out", "out"])
    add("unknown-algo", ["train", "--algo", "magic", "--out", "out"])
    for flag in (
        "--actual.noise-std",
        "--weather-noise.kc-std",
        "--weather-noise.et0-relative-std",
        "--forecast-noise.et0-std-per-lead-mm",
        "--forecast-noise.rain-std-per-lead-mm",
        "--forecast-noise.kc-std-per-lead",
        "--sensor.noise-std",
    ):
        add(f"noise{flag.replace('--', '-').replace('.', '-')}-1e6", [*ev, flag, "1e6"])
        add(f"noise{flag.replace('--', '-').replace('.', '-')}-nan", [*ev, flag, "nan"])
        add(f"noise{flag.replace('--', '-').replace('.', '-')}-negative", [*ev, flag, "-1"])

    # Checkpoints.
    add("checkpoint-missing", ["evaluate", "--checkpoint", "nope", "--out", "out"])
    add("checkpoint-with-rules", [*ev, "--checkpoint", "/nonexistent"])
    add(
        "checkpoint-empty-folder",
        ["evaluate", "--checkpoint", "run", "--out", "out"],
        {"run/config.json": "{}"},
    )
    add(
        "checkpoint-garbage",
        ["evaluate", "--checkpoint", "run", "--out", "out"],
        {"run/config.json": '{"algo": "scmarl"}', "run/checkpoints/last.pt": "not a zip"},
    )
    evil = "b64:" + base64.b64encode(pickle.dumps(Evil())).decode()
    add(
        "checkpoint-malicious-pickle",
        ["evaluate", "--checkpoint", "run", "--out", "out"],
        {"run/config.json": '{"algo": "scmarl"}', "run/checkpoints/last.pt": evil},
        must_not_exist=["pwned.txt"],
    )
    add(
        "surrogate-garbage",
        ["evaluate", "--scheduler", "scmarl+mpc", "--surrogate", "s.pt", "--out", "out"],
        {"s.pt": "garbage"},
    )

    # Weather files.
    weather_header = "date,tavg_c,precip_mm,et0_mm\n"
    for name, text in {
        "nan": weather_header + "2022-05-15,10,nan,3\n",
        "negative-rain": weather_header + "2022-05-15,10,-1,3\n",
        "bad-date": weather_header + "2022-13-45,10,0,3\n",
        "missing-column": "date,tavg_c,precip_mm\n2022-05-15,10,0\n",
        "empty": "",
        "et0-1e6": weather_header + "2022-05-15,10,0,1e6\n",
        "duplicate-date": weather_header + "2022-05-15,10,0,3\n2022-05-15,10,0,3\n",
    }.items():
        add(f"weather-{name}", [*ev, "--weather", "w.csv"], {"w.csv": text})

    # The advice inputs.
    adv = [
        "advise",
        "--field-csv",
        "{field}",
        "--weather",
        "{weather}",
        "--day",
        "2025-06-20",
        "--no-store",
    ]
    sensors = "date,time,zone,theta\n"
    for name, text in {
        "percent": sensors + "2025-05-16,06:30,north,33.8\n",
        "unknown-zone": sensors + "2025-05-16,06:30,east,0.3\n",
        "bad-time": sensors + "2025-05-16,25:99,north,0.3\n",
        "not-a-number": sensors + "2025-05-16,06:30,north,wet\n",
        "conflicting-duplicate": sensors
        + "2025-05-16,06:30,north,0.3\n2025-05-16,06:30,north,0.2\n",
    }.items():
        add(f"sensor-log-{name}", [*adv, "--sensor-log", "s.csv"], {"s.csv": text})
    fc = "issue_date,lead_day,et0_mm,precip_mm\n"
    for name, text in {
        "gapped-leads": fc + "2025-06-20,0,4,0\n2025-06-20,2,4,0\n",
        "negative-rain": fc + "2025-06-20,0,4,-3\n",
        "empty": "",
    }.items():
        add(
            f"forecast-{name}",
            [*adv, "--scheduler", "forecast-mpc", "--forecast", "f.csv"],
            {"f.csv": text},
        )
    add(
        "irrigation-log-unknown-zone",
        [*adv, "--irrigation-log", "i.csv"],
        {"i.csv": "date,zone,amount_mm\n2025-05-15,east,30\n"},
    )
    add("advise-mpc-without-forecast", [*adv, "--scheduler", "forecast-mpc"])
    add("advise-day-before-season", [*adv[:-3], "--day", "2025-04-01", "--no-store"])
    return out


def main() -> None:
    data = cases()
    ids = [c["id"] for c in data]
    assert len(ids) == len(set(ids)), "duplicate case ids"
    (HERE / "corpus.json").write_text(json.dumps(data, indent=1) + "\n")
    print(f"{len(data)} cases written to {HERE / 'corpus.json'}")


if __name__ == "__main__":
    main()
