"""Soak benchmark: thousands of generated seasons, and a training run killed and resumed.

1. **Seasons.** ``--seasons`` generated 153-day Lethbridge seasons (the weather generator, Kc from
   its temperatures) × the 3 Lethbridge zones, under random legal schedules (each day the field
   irrigates with probability ``--p-irrigate``, each zone then gets an amount uniform in
   [u_min, u_max]), ``--batch`` seasons per solver call, the default (adaptive, compiled)
   solver. Reports the largest water-balance error, whether any state became non-finite, the
   resident memory after every batch (it must not grow) and zone-days per second.
2. **Kill and resume.** One ``--train-episodes`` training (default profile, checkpoint every
   update) run by ``scmarl train`` in a subprocess that is SIGKILLed every ``--kill-every``
   seconds and restarted until it finishes, against the same run uninterrupted: the final
   metrics must be equal (every ``metrics.jsonl`` row; the files byte for byte).

Usage::

    python benchmarks/soak.py                       # 1,000 seasons + a 2,000-episode run
    python benchmarks/soak.py --seasons 50 --batch 25 --train-episodes 0 --json   # quick
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from scmarl.crop.kc import crop_coefficient
from scmarl.field import Field
from scmarl.physics.solver import DailyForcing, RichardsSolver
from scmarl.weather.generator import WeatherGenerator

#: Seasons simulated, seasons per solver call, probability of an irrigation day.
DEFAULT_SEASONS = 1000
DEFAULT_BATCH = 100
DEFAULT_P_IRRIGATE = 0.3
#: Episodes of the kill-and-resume training, seconds between kills.
DEFAULT_TRAIN_EPISODES = 2000
DEFAULT_KILL_EVERY_S = 12.0
#: Restarts allowed before the kill-and-resume part gives up.
MAX_RESTARTS = 100


def _rss_mb() -> float:
    """Resident set size of this process now [MiB] (Linux /proc)."""
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def soak_seasons(n_seasons: int, batch: int, p_irrigate: float, seed: int = 0) -> dict:
    """Simulate the seasons in batches; returns the figures of part 1."""
    f = Field.lethbridge()
    m = f.n_zones
    solver = RichardsSolver(f.grid)
    gen = torch.Generator().manual_seed(seed)
    u_min, u_max = f.irrigation_bounds_mm()
    worst_balance, non_finite, zone_days = 0.0, 0, 0
    rss, t_solver = [], 0.0
    t0 = time.perf_counter()
    done = 0
    while done < n_seasons:
        k = min(batch, n_seasons - done)
        w = WeatherGenerator().sample(k, gen)
        kc = crop_coefficient(w.tavg_c)  # [k, days]
        n_days = w.precip_mm.shape[1]
        soil = type(f.soil_parameters())(*[t.repeat(k) for t in f.soil_parameters()])
        stress = type(f.stress_parameters())(*[t.repeat(k) for t in f.stress_parameters()])
        heads = f.initial_heads().repeat(k, 1)
        for d in range(n_days):
            c = torch.rand(k, 1, generator=gen, dtype=torch.float64) < p_irrigate
            u = u_min + (u_max - u_min) * torch.rand(k, m, generator=gen, dtype=torch.float64)
            u = torch.where(c, u, 0.0).reshape(-1)
            day = DailyForcing(
                rain_mm=w.precip_mm[:, d].repeat_interleave(m),
                irrigation_mm=u,
                et0_mm=w.et0_mm[:, d].repeat_interleave(m),
                kc=kc[:, d].repeat_interleave(m),
            )
            ts = time.perf_counter()
            out = solver.step(heads, soil, stress, day)
            t_solver += time.perf_counter() - ts
            heads = out.heads
            worst_balance = max(worst_balance, float(out.balance.balance_error.abs().max()))
            non_finite += int((~torch.isfinite(heads)).any(-1).sum())
            zone_days += k * m
        done += k
        rss.append(_rss_mb())
    wall = time.perf_counter() - t0
    return {
        "seasons": n_seasons,
        "zones": m,
        "days_per_season": int(n_days),
        "zone_days": zone_days,
        "max_balance_error_mm": worst_balance,
        "columns_with_non_finite_heads": non_finite,
        "rss_mb_after_each_batch": [round(v, 1) for v in rss],
        "rss_growth_mb": round(rss[-1] - rss[0], 1),
        "wall_s": wall,
        "solver_s": t_solver,
        "zone_days_per_s": zone_days / wall,
        "solver_zone_days_per_s": zone_days / t_solver,
    }


def _train_cmd(out: Path, name: str, episodes: int) -> list[str]:
    cfg = out / "soak_config.json"
    if not cfg.exists():
        cfg.write_text(json.dumps({"checkpoint_every": 1}))
    return [
        sys.executable,
        "-m",
        "scmarl.cli",
        "--threads",
        "1",
        "train",
        "--episodes",
        str(episodes),
        "--out",
        str(out),
        "--name",
        name,
        "--logger",
        "none",
        "--no-progress",
        "--config",
        str(cfg),
    ]


def _rows(run: Path) -> list[dict]:
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines() if x]
    return [{k: v for k, v in r.items() if not k.startswith("time/")} for r in rows]


def soak_resume(episodes: int, kill_every: float) -> dict:
    """Part 2: a training SIGKILLed every ``kill_every`` s until it finishes, vs uninterrupted."""
    out = Path(tempfile.mkdtemp(prefix="soak_resume_"))
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    t0 = time.perf_counter()
    quiet = {"env": env, "stdout": subprocess.DEVNULL}  # keeps --json output one object
    subprocess.run(_train_cmd(out, "straight", episodes), check=True, **quiet)
    straight_s = time.perf_counter() - t0
    kills = 0
    t1 = time.perf_counter()
    for _ in range(MAX_RESTARTS):
        proc = subprocess.Popen(
            _train_cmd(out, "killed", episodes), start_new_session=True, **quiet
        )
        try:
            rc = proc.wait(timeout=kill_every)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            kills += 1
            continue
        if rc != 0:
            raise RuntimeError(f"the resumed training exited with {rc}")
        break
    else:
        raise RuntimeError(f"the killed training did not finish in {MAX_RESTARTS} restarts")
    killed_s = time.perf_counter() - t1
    a, b = _rows(out / "straight"), _rows(out / "killed")
    steps = [r["update"] for r in b]
    return {
        "episodes": episodes,
        "kills": kills,
        "updates": len(a),
        "metrics_equal": a == b,
        "metrics_jsonl_byte_identical": (out / "straight" / "metrics.jsonl").read_bytes()
        == (out / "killed" / "metrics.jsonl").read_bytes(),
        "steps_strictly_increasing": steps == sorted(set(steps)),
        "uninterrupted_s": straight_s,
        "killed_and_resumed_s": killed_s,
        "run_dirs": str(out),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seasons", type=int, default=DEFAULT_SEASONS)
    p.add_argument("--batch", type=int, default=DEFAULT_BATCH, help="seasons per solver call")
    p.add_argument("--p-irrigate", type=float, default=DEFAULT_P_IRRIGATE)
    p.add_argument("--train-episodes", type=int, default=DEFAULT_TRAIN_EPISODES, help="0: skip")
    p.add_argument("--kill-every", type=float, default=DEFAULT_KILL_EVERY_S, help="seconds")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args()
    if args.seasons < 1 or args.batch < 1 or not 0 <= args.p_irrigate <= 1:
        p.error("--seasons and --batch must be >= 1 and --p-irrigate in [0, 1]")
    torch.set_num_threads(args.threads)
    out = {
        "benchmark": "soak",
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": {"cpu_count": os.cpu_count(), "torch": torch.__version__},
        "seasons": soak_seasons(args.seasons, args.batch, args.p_irrigate),
    }
    if args.train_episodes > 0:
        out["resume"] = soak_resume(args.train_episodes, args.kill_every)
    out["loadavg"] = os.getloadavg()
    if args.json:
        print(json.dumps(out, indent=2))
        return
    s = out["seasons"]
    print(
        f"{s['seasons']} seasons × {s['zones']} zones × {s['days_per_season']} days: "
        f"max balance error {s['max_balance_error_mm']:.2e} mm, non-finite columns "
        f"{s['columns_with_non_finite_heads']}, {s['zone_days_per_s']:.0f} zone-days/s "
        f"({s['solver_zone_days_per_s']:.0f} in the solver), RSS {s['rss_mb_after_each_batch'][0]}"
        f" → {s['rss_mb_after_each_batch'][-1]} MiB over the batches"
    )
    if "resume" in out:
        r = out["resume"]
        print(
            f"training of {r['episodes']} episodes killed {r['kills']} times: metrics equal the "
            f"uninterrupted run: {r['metrics_equal']} ({r['updates']} updates; "
            f"{r['uninterrupted_s']:.0f} s straight, {r['killed_and_resumed_s']:.0f} s killed)"
        )


if __name__ == "__main__":
    main()
