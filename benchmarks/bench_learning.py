"""Does PPO learn? Train SCMARL / DMARL briefly, then evaluate on held-out weather vs baselines.

1. Trains every (algo, learning-rate / reward-scale configuration, seed) with
   :func:`scmarl.training.train` (at most ``--jobs`` processes at once, one torch thread each),
   recording the wall-clock per run and the final mean episode reward per agent (mean of the last
   5 updates, raw rewards).
2. Evaluates each trained policy deterministically (distribution modes) on ``--eval-episodes``
   held-out episodes, ``--eval-batch`` fields at a time, with the training env settings (same
   episode length, solver steps, rewards, process / output / weather-observation noise). The
   weather is a :class:`~scmarl.weather.sampler.TrainingWeatherSampler` over the held-out seasons
   Lethbridge CDA 2023–2024 and Lethbridge Demo Farm IMCIN 2022–2024 (rain, temperature → Kc,
   rooting depth, canopy; ET0 drawn uniformly as in training) when the data folder is present,
   else the weather generator under other env seeds. The baselines run on the very same episodes
   (same env seeds: weather, start days and noise draws are identical; the random policy uses its
   own generator):

   * ``random``: c ~ U{0, 1}, a_i ~ U[0, u_max];
   * ``never``: c = 0, a = 0;
   * ``always_max``: c = 1, a_i = u_max every day;
   * ``triggered`` (docs/model.md): irrigate when any zone's θ_RZ (the env's true, noise-free
     ``theta_rz_true`` diagnostic of the previous step, i.e. the current state) is below ν_lo; each
     zone then gets (ν_hi − θ_RZ)·z_r clipped to [u_min, u_max] (literal clip: zones already above
     ν_hi get u_min);
   * ``triggered_zero``: the same, but zones with no deficit get 0 (the default of
     :class:`scmarl.schedulers.TriggeredScheduler`).

   Metrics (mean over episodes): episode reward per agent (coordinator, zone_i; raw) and their
   sum, the fraction of zone-days with the true θ_RZ inside [ν_lo, ν_hi], the fraction with the
   observed θ_RZ (the one the rewards use) inside, and the applied irrigation per episode [mm,
   mean over fields and zones].
3. Writes ``results.json`` and ``results.md`` to ``--out`` and prints the table.

Usage::

    python benchmarks/bench_learning.py --episodes 640 --envs 32 --steps-per-day 12 \
        --algos scmarl dmarl --seeds 0 1 2 --lr 3e-4 1e-5 --reward-scale 1e-3 1 \
        --max-seeds 3 1 --out benchmarks/learning_results
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import json
import math
import multiprocessing as mp
import os
import time
from pathlib import Path

import torch

TRAIN_SEEDS_OFFSET = 0
#: Env seed of the first evaluation chunk (far from the training seeds 0, 1, 2, ...).
EVAL_SEED = 10_000
LOCAL_HELD_OUT = (
    ("lethbridge_cda", 2023),
    ("lethbridge_cda", 2024),
    ("lethbridge_demo_farm_imcin", 2022),
    ("lethbridge_demo_farm_imcin", 2023),
    ("lethbridge_demo_farm_imcin", 2024),
)
BASELINES = ("random", "never", "always_max", "triggered", "triggered_zero")
#: A finished run's results (training and evaluation), written next to its checkpoint: a
#: re-invocation reuses it instead of recomputing.
RESULT_FILE = "bench_result.json"


#: Env seed of the first validation chunk (training-role seasons; far from the training seeds
#: and from EVAL_SEED). Profiles and settings are chosen on this set, never on the held-out one.
VALIDATION_SEED = 20_000
#: Evaluation sets: ``heldout`` (the seasons above, for reporting) and ``validation`` (new
#: episodes of the training-role seasons, for choosing between configurations).
EVAL_SETS = ("validation", "heldout")


# ----------------------------------------------------------------------------- evaluation
def validation_weather(episode_days: int):
    """(weather source, description) of the validation set: training-role seasons (the
    generator without a data folder), under env seeds disjoint from training."""
    from scmarl.weather.sampler import SamplerConfig, TrainingWeatherSampler
    from scmarl.weather.seasons import find_weather_dir, load_seasons, training_seasons

    if find_weather_dir(required=False) is not None:
        src = TrainingWeatherSampler(
            SamplerConfig(window_days=episode_days, source="historical"),
            seasons=load_seasons(training_seasons()),
        )
        return src, "training-role seasons (new windows, ET0 draws and noise)"
    src = TrainingWeatherSampler(SamplerConfig(window_days=episode_days, source="generated"))
    return src, "weather generator, env seeds disjoint from training"


def eval_weather(eval_set: str, episode_days: int):
    """(weather source, description, first env seed) of an evaluation set."""
    if eval_set == "validation":
        return (*validation_weather(episode_days), VALIDATION_SEED)
    if eval_set == "heldout":
        return (*held_out_weather(episode_days), EVAL_SEED)
    raise ValueError(f"eval set must be one of {EVAL_SETS}, got {eval_set!r}")


def held_out_weather(episode_days: int):
    """(weather source, description): held-out seasons if the data is there, else generated."""
    from scmarl.weather.sampler import SamplerConfig, TrainingWeatherSampler
    from scmarl.weather.seasons import find_weather_dir, load_seasons

    root = find_weather_dir(required=False)
    if root is not None:
        seasons = load_seasons(LOCAL_HELD_OUT, root=root)
        src = TrainingWeatherSampler(
            SamplerConfig(window_days=episode_days, source="historical"), seasons=seasons
        )
        names = ", ".join(f"{s} {y}" for s, y in LOCAL_HELD_OUT)
        return src, f"historical held-out seasons ({names}); ET0 uniform [1.04, 9] as in training"
    src = TrainingWeatherSampler(SamplerConfig(window_days=episode_days, source="generated"))
    return src, "weather generator (no data folder), env seeds disjoint from training"


def make_eval_env(cfg, batch: int, seed: int, eval_set: str = "heldout"):
    """The training env settings of ``cfg`` (a TrainConfig) with an evaluation set's weather."""
    from torchrl.envs import TransformedEnv

    from scmarl.envs import IrrigationEnv, IrrigationEnvConfig, make_observation_scaling
    from scmarl.physics.solver import SolverConfig

    solver = SolverConfig(compile=False)
    if cfg.steps_per_day is not None:
        solver = dataclasses.replace(solver, steps_per_day=cfg.steps_per_day)
    env_cfg = IrrigationEnvConfig(episode_days=cfg.episode_days, solver=solver, **cfg.env_kwargs)
    weather, _, _ = eval_weather(eval_set, cfg.episode_days)
    base = IrrigationEnv(
        field=cfg.make_field(),
        batch_size=batch,
        config=env_cfg,
        weather=weather,
        seed=seed,
        zone_layout=cfg.zone_layout,
    )
    env = TransformedEnv(base)
    if cfg.observation_scaling:
        env.append_transform(make_observation_scaling(base))
    return env


def _baseline_actor(name: str, base, gen: torch.Generator):
    """fn(td, prev_diag) -> writes (coordinator, action) and (zone_i, action)."""
    cg = base.coordinator_group
    b, m = base.batch_size[0], base.n_zones
    odt = base.observation_dtype
    u_max_m = base.u_max_m.to(odt)  # [M] m/day
    lo, hi = base.field.band(base.dtype)
    u_min_mm, u_max_mm = base.field.irrigation_bounds_mm(base.dtype)

    def act(td, diag):
        if name == "random":
            c = torch.randint(0, 2, (b, 1), generator=gen)
            a = torch.rand(b, m, generator=gen, dtype=torch.float64).to(odt) * u_max_m
        elif name == "never":
            c = torch.zeros(b, 1, dtype=torch.int64)
            a = torch.zeros(b, m, dtype=odt)
        elif name == "always_max":
            c = torch.ones(b, 1, dtype=torch.int64)
            a = u_max_m.expand(b, m).clone()
        else:  # triggered rules on the current true θ_RZ
            th = diag.get("theta_rz_true")  # [B, M]
            zr = base.weather_at("rooting_depth_m")  # [B]
            trig = (th < lo).any(-1)  # [B]
            deficit = (hi - th) * zr.unsqueeze(-1) * 1000.0
            u = torch.minimum(torch.maximum(deficit, u_min_mm), u_max_mm)
            if name == "triggered_zero":
                u = torch.where(deficit > 0, u, torch.zeros_like(u))
            u = torch.where(trig.unsqueeze(-1), u, torch.zeros_like(u))
            c = trig.long().unsqueeze(-1)
            a = torch.minimum((u / 1000.0).to(odt), u_max_m)
        td.set((cg, "action"), c)
        return base.set_zone_actions(td, a)

    return act


def evaluate(
    policy_name: str,
    cfg,
    n_episodes: int,
    batch: int,
    trained_policy=None,
    eval_set: str = "heldout",
) -> dict:
    """Metrics of one policy on an evaluation set's episodes (chunks seeded seed0 + k)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

    seed0 = eval_weather(eval_set, cfg.episode_days)[2]
    sums: dict[str, float] = {}
    n_done = 0
    k = 0
    while n_done < n_episodes:
        bsz = min(batch, n_episodes - n_done)
        env = make_eval_env(cfg, bsz, seed0 + k, eval_set)
        base = env.base_env
        cg, zones = base.coordinator_group, base.zone_groups
        lo, hi = base.field.band(base.dtype)
        gen = torch.Generator().manual_seed(seed0 + 7 + k)
        actor = None if trained_policy is not None else _baseline_actor(policy_name, base, gen)
        td = env.reset()
        # Zone rewards per zone whatever the layout (the stacked group holds all M zones).
        zone_names = list(base.zone_agents) if base.stacked else list(zones)
        rewards = {g: torch.zeros(bsz, dtype=torch.float64) for g in (cg, *zone_names)}
        in_true = torch.zeros(bsz, base.n_zones, dtype=torch.float64)
        in_obs = torch.zeros_like(in_true)
        irr = torch.zeros_like(in_true)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            for _ in range(cfg.episode_days):
                diag = td.get("diagnostics")
                if trained_policy is not None:
                    td = trained_policy(td)
                else:
                    td = actor(td, diag)
                td = env.step(td)
                nxt = td.get("next")
                rewards[cg] += nxt.get((cg, "reward")).reshape(bsz).to(torch.float64)
                zr = base.zone_values(nxt, "reward").reshape(bsz, -1).to(torch.float64)
                for i, z in enumerate(zone_names):
                    rewards[z] += zr[:, i]
                d = nxt.get("diagnostics")
                tt, to = d.get("theta_rz_true"), d.get("theta_rz")
                in_true += ((tt >= lo) & (tt <= hi)).to(torch.float64)
                in_obs += ((to >= lo) & (to <= hi)).to(torch.float64)
                irr += d.get("irrigation_mm")
                td = step_mdp(td)
        env.close(raise_if_closed=False)
        add = {f"reward/{g}": float(r.sum()) for g, r in rewards.items()}
        add["reward/sum"] = float(sum(r for r in rewards.values()).sum())
        add["band_frac_true"] = float(in_true.mean(-1).sum()) / cfg.episode_days
        add["band_frac_obs"] = float(in_obs.mean(-1).sum()) / cfg.episode_days
        add["irrigation_mm"] = float(irr.mean(-1).sum())
        for key, v in add.items():
            sums[key] = sums.get(key, 0.0) + v
        n_done += bsz
        k += 1
    return {key: v / n_episodes for key, v in sums.items()}


# ----------------------------------------------------------------------------- workers
def _job(kind: str, spec: dict) -> dict:
    torch.set_num_threads(1)
    from scmarl.training import TrainConfig, train
    from scmarl.training.trainer import load_trained_agents

    cfg = TrainConfig(**spec["config"])
    sets = spec["eval_sets"]
    if kind == "baselines":
        out = {}
        for name in BASELINES:
            out[name] = {}
            for es in sets:
                t0 = time.perf_counter()
                ev = evaluate(name, cfg, spec["eval_episodes"], spec["eval_batch"], eval_set=es)
                out[name][es] = dict(ev, eval_s=time.perf_counter() - t0)
        return {"kind": "baselines", "results": out}
    done_file = Path(cfg.out_dir) / str(cfg.run_name) / RESULT_FILE
    if done_file.exists():  # finished and evaluated in an earlier invocation
        return json.loads(done_file.read_text())
    t0 = time.perf_counter()
    result = train(cfg)
    wall = time.perf_counter() - t0
    h = result.history
    run_dir = result.run_dir
    wall_file = run_dir / "bench_wall.json"
    if h and sum(r["time/collect_s"] for r in h) > wall * 1.5 and wall_file.exists():
        wall = json.loads(wall_file.read_text())["wall_s"]  # resumed finished run: reuse
    else:
        wall_file.write_text(json.dumps({"wall_s": wall}))
    tail = h[-5:]
    final = {
        k.split("/")[1]: sum(r[k] for r in tail) / len(tail)
        for k in h[-1]
        if k.endswith("/episode_reward")
    }
    first = {
        k.split("/")[1]: sum(r[k] for r in h[:5]) / len(h[:5])
        for k in h[0]
        if k.endswith("/episode_reward")
    }
    steady = h[1:] if len(h) > 1 else h
    s_per_update = sum(
        r["time/collect_s"] + r["time/advantage_s"] + r["time/update_s"] for r in steady
    ) / len(steady)
    trained = load_trained_agents(run_dir)
    evals = {}
    for es in sets:
        t1 = time.perf_counter()
        ev = evaluate("trained", cfg, spec["eval_episodes"], spec["eval_batch"], trained.policy, es)
        evals[es] = dict(ev, eval_s=time.perf_counter() - t1)
    out = {
        "kind": "run",
        "algo": cfg.algo,
        "profile": cfg.profile,
        "lr": cfg.lr,
        "reward_scale": cfg.reward_scale,
        "seed": cfg.seed,
        "run_dir": str(run_dir),
        "updates": len(h),
        "episodes": len(h) * cfg.num_envs,
        "wall_s": wall,
        "s_per_update": s_per_update,
        "extrapolated_9800_h": s_per_update * math.ceil(9800 / cfg.num_envs) / 3600,
        "train_reward_first5": first,
        "train_reward_last5": final,
        "eval": evals,
    }
    done_file.write_text(json.dumps(out, indent=2))
    return out


# ----------------------------------------------------------------------------- report
def _fmt(x: float) -> str:
    return f"{x:.3g}" if abs(x) < 1e4 else f"{x:.3e}"


def _run_label(r: dict) -> str:
    if r.get("profile"):
        return f"{r['algo']} {r['profile']}"
    return f"{r['algo']} lr={r['lr']:g} rs={r['reward_scale']:g}"


def _ci95(values: list[float]) -> float:
    """Half-width of the 95 % t-interval of the mean (0 for one value)."""
    n = len(values)
    if n < 2:
        return 0.0
    from scipy import stats

    mean = sum(values) / n
    sd = (sum((v - mean) ** 2 for v in values) / (n - 1)) ** 0.5
    return float(stats.t.ppf(0.975, n - 1) * sd / n**0.5)


#: Above this many zones the tables show the zones' summed reward instead of one column each.
MAX_ZONE_COLUMNS = 4


def markdown(res: dict) -> str:
    groups = res["groups"]
    coord, zones = groups[0], groups[1:]
    wide = len(zones) > MAX_ZONE_COLUMNS
    shown = [coord, f"{len(zones)} zones"] if wide else groups
    cols = [f"R {g}" for g in shown] + ["R sum", "in band (true)", "in band (obs)", "irr mm"]
    lines: list[str] = []

    def row(name, ev, ci=None):
        vals = [ev[f"reward/{g}"] for g in groups]
        if wide:
            vals = [vals[0], sum(vals[1:])]
        cells = [_fmt(v) for v in vals]
        total = _fmt(ev["reward/sum"])
        if ci is not None:
            total += f" ± {_fmt(ci)}"
        cells += [
            total,
            f"{ev['band_frac_true']:.3f}",
            f"{ev['band_frac_obs']:.3f}",
            f"{ev['irrigation_mm']:.1f}",
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")

    for es in res["eval_sets"]:
        lines += [
            f"### {es}: {res['eval_episodes']} episodes of {res['episode_days']} days, "
            f"deterministic policies, noise on; weather: {res['weather'][es]}; "
            f"{res['episodes']} training episodes, B={res['num_envs']}.",
            "",
            "| policy | " + " | ".join(cols) + " |",
            "|---|" + "---|" * len(cols),
        ]

        for name in BASELINES:
            if name in res["baselines"]:
                row(name, res["baselines"][name][es])
        for r in sorted(res["runs"], key=lambda r: (_run_label(r), r["seed"])):
            row(f"{_run_label(r)} s{r['seed']}", r["eval"][es])
        for key, agg in res["aggregates"].items():
            row(f"**{key}: mean of {agg['n']} seeds (± 95 % CI)**", agg[es], agg["ci95"][es])
        lines.append("")
    lines += [
        "Training runs (raw episode rewards per agent, mean of the first / last 5 updates):",
        "",
        "| run | wall s | s/update | 9,800-ep min | R first5 (sum) | R last5 (sum) "
        "| last5 per agent |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in sorted(res["runs"], key=lambda r: (_run_label(r), r["seed"])):
        f5, l5 = r["train_reward_first5"], r["train_reward_last5"]
        per = ", ".join(f"{g}={_fmt(v)}" for g, v in l5.items())
        lines.append(
            f"| {_run_label(r)} s{r['seed']} "
            f"| {r['wall_s']:.0f} | {r['s_per_update']:.2f} "
            f"| {60 * r['extrapolated_9800_h']:.1f} "
            f"| {_fmt(sum(f5.values()))} | {_fmt(sum(l5.values()))} | {per} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=640)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--algos", nargs="+", default=["scmarl", "dmarl"])
    p.add_argument("--envs", type=int, default=None, help="parallel fields B in training")
    p.add_argument(
        "--profiles",
        nargs="+",
        default=None,
        help="training profiles (scmarl.training.profiles); replaces the --lr grid",
    )
    p.add_argument("--lr", type=float, nargs="+", default=[3e-4, 1e-5])
    p.add_argument(
        "--reward-scale", type=float, nargs="+", default=[1e-3, 1.0], help="zipped with --lr"
    )
    p.add_argument(
        "--max-seeds",
        type=int,
        nargs="+",
        default=None,
        help="per (lr, reward-scale) configuration: use only the first k seeds",
    )
    p.add_argument("--steps-per-day", type=int, default=None, help="fixed solver steps")
    p.add_argument("--episode-days", type=int, default=30)
    p.add_argument("--eval-episodes", type=int, default=200)
    p.add_argument("--eval-batch", type=int, default=200, help="fields per evaluation batch")
    p.add_argument("--eval-sets", nargs="+", default=list(EVAL_SETS), choices=EVAL_SETS)
    p.add_argument("--jobs", type=int, default=2, help="processes at once")
    p.add_argument("--runs-dir", default="/tmp/learning_runs")
    p.add_argument("--out", default="benchmarks/learning_results")
    p.add_argument("--no-baselines", action="store_true")
    p.add_argument(
        "--config",
        default=None,
        help="JSON file of TrainConfig fields applied to every run (e.g. field_zones, "
        "zone_layout); the profile and the flags above come first",
    )
    args = p.parse_args()
    torch.set_num_threads(1)
    from scmarl.training import TrainConfig

    base_cfg = {
        "episodes": args.episodes,
        "episode_days": args.episode_days,
        "steps_per_day": args.steps_per_day,
        "logger": "none",
        "progress": False,
        "num_threads": 1,
        "out_dir": args.runs_dir,
    }
    if args.envs is not None:
        base_cfg["num_envs"] = args.envs
    if args.config is not None:
        base_cfg.update(json.loads(Path(args.config).read_text()))
    common = {
        "eval_episodes": args.eval_episodes,
        "eval_batch": args.eval_batch,
        "eval_sets": args.eval_sets,
    }
    # Each configuration: (name, TrainConfig fields).
    configs: list[tuple[str, dict, int]] = []
    if args.profiles:
        for prof in args.profiles:
            fields = dataclasses.asdict(TrainConfig.from_profile(prof, **base_cfg))
            configs.append((prof, fields, len(args.seeds)))
    else:
        if len(args.reward_scale) != len(args.lr):
            p.error("--reward-scale needs one value per --lr")
        max_seeds = args.max_seeds or [len(args.seeds)] * len(args.lr)
        for lr, rs, k in zip(args.lr, args.reward_scale, max_seeds, strict=True):
            fields = dataclasses.asdict(TrainConfig(**base_cfg, lr=lr, reward_scale=rs))
            configs.append((f"lr{lr:g}_rs{rs:g}", fields, k))
    jobs = []
    for tag, fields, k in configs:
        for seed in args.seeds[:k]:
            for algo in args.algos:
                spd = args.steps_per_day or "adaptive"
                name = f"{algo}_{tag}_e{args.episodes}_b{fields['num_envs']}_spd{spd}_s{seed}"
                cfg = dict(fields, algo=algo, seed=seed, run_name=name, seeds=None)
                jobs.append(("run", dict(common, config=cfg)))
    if not args.no_baselines:
        jobs.insert(0, ("baselines", dict(common, config=dict(configs[0][1], algo="scmarl"))))

    t0 = time.perf_counter()
    results = []
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx) as pool:
        futs = {
            pool.submit(_job, kind, spec): spec["config"].get("run_name") for kind, spec in jobs
        }
        for fut in cf.as_completed(futs):
            r = fut.result()
            results.append(r)
            tag = futs[fut] if r["kind"] == "run" else "baselines"
            print(f"[{time.perf_counter() - t0:7.0f} s] done {tag}", flush=True)

    from scmarl.envs import IrrigationEnvConfig

    runs = [r for r in results if r["kind"] == "run"]
    base = next((r["results"] for r in results if r["kind"] == "baselines"), {})
    ev0 = runs[0]["eval"] if runs else next(iter(base.values()))
    ev0 = ev0[args.eval_sets[0]]
    groups = [k.split("/", 1)[1] for k in ev0 if k.startswith("reward/") and k != "reward/sum"]
    by_config: dict[str, list[dict]] = {}
    for r in runs:
        by_config.setdefault(_run_label(r), []).append(r["eval"])
    aggregates = {}
    for key, evs in by_config.items():
        if len(evs) < 2:
            continue
        agg: dict = {"n": len(evs), "ci95": {}}
        for es in args.eval_sets:
            agg[es] = {m: sum(e[es][m] for e in evs) / len(evs) for m in evs[0][es]}
            agg["ci95"][es] = _ci95([e[es]["reward/sum"] for e in evs])
        aggregates[key] = agg
    res = {
        "benchmark": "learning",
        "episodes": args.episodes,
        "num_envs": configs[0][1]["num_envs"],
        "episode_days": args.episode_days,
        "steps_per_day": args.steps_per_day or "adaptive",
        "eval_episodes": args.eval_episodes,
        "eval_sets": args.eval_sets,
        "eval_seed": {es: eval_weather(es, args.episode_days)[2] for es in args.eval_sets},
        "weather": {es: eval_weather(es, args.episode_days)[1] for es in args.eval_sets},
        "env": {k: v for k, v in IrrigationEnvConfig().__dict__.items() if k != "solver"},
        "groups": groups,
        "total_wall_s": time.perf_counter() - t0,
        "cpu_count": os.cpu_count(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "loadavg": os.getloadavg(),
        "baselines": base,
        "runs": runs,
        "aggregates": aggregates,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(res, indent=2, default=str))
    md = markdown(res)
    (out / "results.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
