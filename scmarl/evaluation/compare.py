"""``scmarl compare``: the paper's comparison tables from our own trained agents (Tables 1 and 4).

Runs a set of schedulers (default :data:`DEFAULT_COMPARE_SCHEDULERS`: triggered, DMARL, SCMARL,
LB-MA-MPC, SCMARL + MPC, SCMARL + physics MPC, centralized) through the season-long closed loop
(EKF, forecasts over :data:`DEFAULT_HORIZON` days) on N noise seeds and writes

* ``comparison.md`` / ``comparison.json``: Table 1 (SCMARL vs DMARL) and Table 4 (SCMARL + MPC
  vs LB-MA-MPC) — total irrigation (sum over zones, the paper's convention, and the area-weighted
  mean depth), IWUE (paper convention and physical), mean ± std over seeds, relative differences
  and whether the paper's orderings hold — next to the paper's numbers (paper §7), and one row per
  scheduler;
* the season outputs of :func:`~scmarl.evaluation.outputs.write_outputs` (``metrics.json``,
  ``schedule.csv``, ``metrics_table.md``, the side-by-side ``season.png``) and one figure per
  table pair (``season_table1.png``, ``season_table4.png``).

Trained inputs come from one folder (``--runs``): ``scmarl/``, ``dmarl/``, ``centralized/`` and
``decentralized/`` training runs and ``surrogate/model.pt``. Each of those may be one run folder
or hold several (``scmarl/seed_0`` … as ``scmarl train --seeds`` and ``scmarl sweep`` write
them): every scheduler built on trained agents is then evaluated on each training run × noise
seed, and the tables average over all of them. What a requested scheduler needs and
is missing is trained first, with a message and progress bars (``--train-episodes`` and
``--train-config`` set the training budget; ``--no-train`` stops with the command to run
instead). Every finished season is stored in ``seasons/`` of the output folder as it ends, and
a rerun picks the stored ones up (nothing is lost when a long comparison is interrupted).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pickle
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from scmarl.cli_support import check_output_dir
from scmarl.evaluation.metrics import season_metrics, summarize
from scmarl.evaluation.outputs import plot_seasons, write_outputs
from scmarl.evaluation.parsers import (  # re-exported: they used to live here
    DEFAULT_COMPARE_OUT,
    DEFAULT_COMPARE_SCHEDULERS,
    DEFAULT_COMPARE_SEEDS,
    DEFAULT_RUNS_DIR,
    add_compare_parser,  # noqa: F401
    mpc_config_from_args,
    season_config_from_args,
)
from scmarl.evaluation.season import (
    DEFAULT_STATION,
    SeasonConfig,
    SeasonResult,
    SeasonRunner,
    load_evaluation_weather,
)
from scmarl.schedulers.horizon import DEFAULT_HORIZON

#: Sub-folder of ``--runs`` holding the surrogate (the model file is
#: :data:`scmarl.surrogate.train.MODEL_FILE`, as ``scmarl surrogate train`` writes it).
SURROGATE_DIR = "surrogate"
#: Sub-folder of the output folder holding the finished seasons.
SEASONS_DIR = "seasons"
COMPARISON_MD, COMPARISON_JSON = "comparison.md", "comparison.json"
#: The paper's pairs (paper §7): table name → (proposed, baseline).
TABLE_PAIRS = {
    "Table 1: SCMARL alone vs DMARL": ("scmarl", "dmarl"),
    "Table 4: SCMARL + MPC vs LB-MA-MPC": ("scmarl+mpc", "lb-ma-mpc"),
}
#: The paper's 2022 results (paper §7, Tables 1 and 4; its simulator): scheduler → (total
#: irrigation, sum of zones [m], IWUE paper convention [kg/m³]).
PAPER_RESULTS = {
    "scmarl": (0.785, 1.118),
    "dmarl": (0.800, 1.097),
    "scmarl+mpc": (0.774, 1.134),
    "lb-ma-mpc": (0.806, 1.067),
}
#: Metrics of the comparison tables (key of :func:`season_metrics`, label).
COMPARE_METRICS = (
    ("irrigation_total_sum_zones_m", "total irrigation, sum of zones [m]"),
    ("irrigation_mean_depth_m", "mean irrigation depth [m]"),
    ("iwue_paper_kg_m3", "IWUE, paper convention [kg/m3]"),
    ("iwue_physical_kg_m3", "IWUE, physical [kg/m3]"),
    ("yield_field_kg_m2", "field yield [kg/m2]"),
    ("irrigation_events", "irrigation events"),
    ("band_violation_integral_total", "band-violation integral"),
)


# ----------------------------------------------------------------------------- schedulers
@dataclass(frozen=True)
class CompareContext:
    """Where the trained inputs are and how the schedulers are built.

    Attributes:
        runs_dir: folder of the training runs and the surrogate.
        surrogate_path: the surrogate file (default ``runs_dir/surrogate/model.pt``).
        horizon: prediction horizon of the horizon schedulers [days].
        unification: LB-MA-MPC unification rule.
        physics_steps_per_day: solver steps per day of the physics MPC (``None``: default).
        device: device of the agents.
        chosen_runs: run folders chosen with :meth:`with_run`, as ``(algo, path)`` pairs.
        mpc: weights and solver settings of the per-zone MPC (``None``: ``MPCConfig()``).
    """

    runs_dir: Path = Path(DEFAULT_RUNS_DIR)
    surrogate_path: Path | None = None
    horizon: int = DEFAULT_HORIZON
    unification: str = "majority"
    physics_steps_per_day: int | None = None
    device: str | None = None
    chosen_runs: tuple[tuple[str, str], ...] = ()
    mpc: Any = None

    @property
    def surrogate_file(self) -> Path:
        from scmarl.surrogate.train import MODEL_FILE

        return self.surrogate_path or self.runs_dir / SURROGATE_DIR / MODEL_FILE

    def run(self, algo: str) -> Path:
        """The run folder of ``algo`` the schedulers are built from: the one chosen with
        :meth:`with_run`, else ``runs_dir/algo``."""
        return Path(dict(self.chosen_runs).get(algo, self.runs_dir / algo))

    def training_runs(self, algo: str) -> list[Path]:
        """Every trained run folder of ``algo``: ``runs_dir/algo`` itself if it is one (the
        layout ``scmarl train --name ALGO`` writes), else the trained run folders below it
        (``scmarl train --seeds`` and ``scmarl sweep`` layouts, e.g. ``ALGO/seed_3``)."""
        root = self.runs_dir / algo
        if _run_is_trained(root, algo):
            return [root]
        below = [*root.glob("*"), *root.glob("*/*")] if root.is_dir() else []
        return sorted(p for p in below if p.is_dir() and _run_is_trained(p, algo))

    def with_run(self, algo: str, path: Path) -> CompareContext:
        """This context with ``algo``'s schedulers built from the run folder ``path``."""
        chosen = dict(self.chosen_runs) | {algo: str(path)}
        return replace(self, chosen_runs=tuple(sorted(chosen.items())))


def _rl(ctx: CompareContext, algo: str):
    from scmarl.schedulers.rl import RLScheduler

    return RLScheduler.from_run(ctx.run(algo), algo=algo, device=ctx.device)


def _zone_agents(ctx: CompareContext):
    from scmarl.schedulers.horizon import load_decentralized_schedulers

    return load_decentralized_schedulers(ctx.run("decentralized"), device=ctx.device)


def _surrogate(ctx: CompareContext):
    from scmarl.surrogate import FieldSurrogate

    return FieldSurrogate.load(ctx.surrogate_file)


def _horizon_config(ctx: CompareContext, model: str):
    from scmarl.schedulers.mpc import HorizonMPCConfig

    return HorizonMPCConfig(
        horizon=ctx.horizon, model=model, physics_steps_per_day=ctx.physics_steps_per_day
    )


def _make_scmarl_mpc(ctx: CompareContext, model: str, algo: str = "scmarl"):
    from scmarl.schedulers.mpc import scmarl_mpc

    sur = _surrogate(ctx) if model == "surrogate" else None
    return scmarl_mpc(
        _rl(ctx, algo), surrogate=sur, config=_horizon_config(ctx, model), mpc_config=ctx.mpc
    )


def _make_lb_ma_mpc(ctx: CompareContext, model: str):
    from scmarl.schedulers.mpc import lb_ma_mpc

    sur = _surrogate(ctx) if model == "surrogate" else None
    return lb_ma_mpc(
        _zone_agents(ctx),
        surrogate=sur,
        rule=ctx.unification,
        config=_horizon_config(ctx, model),
        mpc_config=ctx.mpc,
    )


def _make_rule(name: str):
    from scmarl.evaluation.cli import RULE_SCHEDULERS

    return RULE_SCHEDULERS[name]()


def _make_decentralized(ctx: CompareContext):
    from scmarl.schedulers.horizon import DecentralizedScheduler

    return DecentralizedScheduler(_zone_agents(ctx), rule=ctx.unification)


@dataclass(frozen=True)
class SchedulerSpec:
    """A scheduler of the comparison: what it needs and how it is built."""

    needs: tuple[str, ...]
    build: Callable[[CompareContext], Any]
    description: str = ""


#: Schedulers ``scmarl compare`` knows, by name. ``needs`` lists training runs (algorithm names,
#: sub-folders of ``--runs``) and ``"surrogate"``.
COMPARE_SCHEDULERS: dict[str, SchedulerSpec] = {
    "triggered": SchedulerSpec((), lambda c: _make_rule("triggered"), "MAD-triggered refill"),
    "never": SchedulerSpec((), lambda c: _make_rule("never"), "no irrigation"),
    "scmarl": SchedulerSpec(("scmarl",), lambda c: _rl(c, "scmarl"), "SCMARL agents alone"),
    "dmarl": SchedulerSpec(("dmarl",), lambda c: _rl(c, "dmarl"), "DMARL agents alone"),
    "centralized": SchedulerSpec(
        ("centralized",), lambda c: _rl(c, "centralized"), "one hybrid agent"
    ),
    "decentralized": SchedulerSpec(
        ("decentralized",), _make_decentralized, "decentralized hybrid agents, no MPC"
    ),
    "lb-ma-mpc": SchedulerSpec(
        ("decentralized", "surrogate"),
        lambda c: _make_lb_ma_mpc(c, "surrogate"),
        "decentralized agents + unification + LSTM MPC",
    ),
    "lb-ma-physics-mpc": SchedulerSpec(
        ("decentralized",),
        lambda c: _make_lb_ma_mpc(c, "physics"),
        "decentralized agents + unification + physics MPC",
    ),
    "scmarl+mpc": SchedulerSpec(
        ("scmarl", "surrogate"),
        lambda c: _make_scmarl_mpc(c, "surrogate"),
        "SCMARL decisions + LSTM MPC",
    ),
    "scmarl+physics-mpc": SchedulerSpec(
        ("scmarl",), lambda c: _make_scmarl_mpc(c, "physics"), "SCMARL decisions + physics MPC"
    ),
    "dmarl+mpc": SchedulerSpec(
        ("dmarl", "surrogate"),
        lambda c: _make_scmarl_mpc(c, "surrogate", "dmarl"),
        "DMARL decisions + LSTM MPC",
    ),
}


#: The training runs that make a scheduler's training seeds, by scheduler (its first need).
def _training_algo(name: str) -> str | None:
    needs = [n for n in COMPARE_SCHEDULERS[name].needs if n != "surrogate"]
    return needs[0] if needs else None


def scheduler_runs(name: str, ctx: CompareContext) -> list[Path | None]:
    """The training runs one scheduler is evaluated on: one per trained run of its agents'
    algorithm (``[None]`` for the rules)."""
    algo = _training_algo(name)
    if algo is None:
        return [None]
    return list(ctx.training_runs(algo))


def build_scheduler(name: str, ctx: CompareContext):
    """The scheduler ``name`` of :data:`COMPARE_SCHEDULERS`, labelled ``name``."""
    if name not in COMPARE_SCHEDULERS:
        raise ValueError(f"unknown scheduler {name!r}; known: {', '.join(COMPARE_SCHEDULERS)}")
    s = COMPARE_SCHEDULERS[name].build(ctx)
    try:
        s.name = name
    except AttributeError:
        pass
    return s


# ----------------------------------------------------------------------------- training inputs
def _run_is_trained(path: Path, algo: str) -> bool:
    from scmarl.training.trainer import CHECKPOINT_FILE, CONFIG_FILE, ZONE_RUN_DIR, training_field

    if not (path / CONFIG_FILE).exists():
        return False
    if algo == "decentralized":
        zones = training_field().zone_names
        return all((path / ZONE_RUN_DIR.format(name=z) / CHECKPOINT_FILE).exists() for z in zones)
    return (path / CHECKPOINT_FILE).exists()


def missing_inputs(names: Sequence[str], ctx: CompareContext) -> list[str]:
    """The runs (algorithm names) and ``"surrogate"`` the schedulers ``names`` need and lack."""
    needed: list[str] = []
    for n in names:
        for need in COMPARE_SCHEDULERS[n].needs:
            if need not in needed:
                needed.append(need)
    out = []
    for need in needed:
        if need == "surrogate":
            if not ctx.surrogate_file.exists():
                out.append(need)
        elif not ctx.training_runs(need):
            out.append(need)
    return out


def ensure_inputs(
    names: Sequence[str],
    ctx: CompareContext,
    *,
    train_overrides: dict[str, Any] | None = None,
    surrogate_overrides: dict[str, Any] | None = None,
    allow_training: bool = True,
    log: Callable[[str], None] = print,
) -> None:
    """Train what the schedulers ``names`` need and ``ctx.runs_dir`` lacks.

    Args:
        names: scheduler names.
        ctx: where the inputs live.
        train_overrides: :class:`~scmarl.training.TrainConfig` fields for missing agents
            (default: the paper's settings).
        surrogate_overrides: ``SurrogateConfig`` fields for a missing surrogate.
        allow_training: if false, raise ``SystemExit`` naming the commands to run instead.
        log: where the messages go.
    """
    missing = missing_inputs(names, ctx)
    if not missing:
        return
    if not allow_training:
        cmds = []
        for need in missing:
            if need == "surrogate":
                cmds.append(f"scmarl surrogate train --out {ctx.surrogate_file.parent}")
            else:
                cmds.append(f"scmarl train --algo {need} --out {ctx.runs_dir} --name {need}")
        raise SystemExit(
            f"scmarl compare: missing trained inputs in {ctx.runs_dir}: {', '.join(missing)}; "
            "train them with: " + "; ".join(cmds)
        )
    for need in missing:
        if need == "surrogate":
            from scmarl.surrogate import SurrogateConfig, train_surrogate

            cfg = SurrogateConfig(**(surrogate_overrides or {}))
            log(
                f"[compare] no surrogate at {ctx.surrogate_file}: training one now "
                f"({cfg.layers} x {cfg.hidden} LSTM per zone, {cfg.lookback}-day look-back)"
            )
            train_surrogate(cfg, out_dir=ctx.surrogate_file.parent)
        else:
            from scmarl.training import TrainConfig, train

            data = dict(train_overrides or {})
            data.update(algo=need, out_dir=str(ctx.runs_dir), run_name=need, seeds=None)
            cfg = TrainConfig.from_dict(data)
            log(
                f"[compare] no trained {need} agents in {ctx.run(need)}: training them now "
                f"({cfg.episodes} episodes, {cfg.num_envs} fields per update, "
                f"{cfg.steps_per_day or 48} solver steps/day)"
            )
            train(cfg)


# ----------------------------------------------------------------------------- running
_WORKER_CACHE: dict[str, Any] = {}


def _season_path(out_dir: Path, name: str, seed: int, run: int | None = None) -> Path:
    """Where a finished season is stored (``run``: index of the training run, for schedulers
    evaluated on several)."""
    safe = name.replace("+", "_plus_").replace("/", "_")
    tag = "" if run is None else f"_run{run}"
    return out_dir / SEASONS_DIR / f"{safe}{tag}_seed{seed}.pkl"


def _store(result: SeasonResult, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(result, fh)
    os.replace(tmp, path)


def _scheduler_for(name: str, run: Path | None, ctx: CompareContext):
    """The scheduler ``name`` built from the training run ``run`` (cached per process)."""
    algo = _training_algo(name)
    sub = ctx if run is None or algo is None else ctx.with_run(algo, run)
    key = json.dumps([name, str(sub)])
    if key not in _WORKER_CACHE:
        _WORKER_CACHE[key] = build_scheduler(name, sub)
    return _WORKER_CACHE[key]


def _runner(runner_args: dict[str, Any]) -> SeasonRunner:
    key = "runner:" + json.dumps(runner_args, default=str)
    if key not in _WORKER_CACHE:
        _WORKER_CACHE[key] = SeasonRunner(**runner_args)
    return _WORKER_CACHE[key]


def _run_one(
    name: str,
    seed: int,
    ctx: CompareContext,
    runner_args: dict[str, Any],
    out_dir: str,
    threads: int | None,
    run: str | None = None,
    run_index: int | None = None,
) -> tuple[str, int, str]:
    """Worker: one scheduler on one seed, stored under ``out_dir/seasons``."""
    import torch

    if threads is not None:
        torch.set_num_threads(threads)
    sched = _scheduler_for(name, None if run is None else Path(run), ctx)
    result = _runner(runner_args).run(sched, seed=seed, progress=False)
    path = _season_path(Path(out_dir), name, seed, run_index)
    _store(result, path)
    return name, seed, str(path)


def run_comparison(
    names: Sequence[str],
    ctx: CompareContext,
    *,
    seeds: int = DEFAULT_COMPARE_SEEDS,
    weather=None,
    config: SeasonConfig | None = None,
    out_dir: str | Path = DEFAULT_COMPARE_OUT,
    jobs: int = 1,
    threads: int | None = 1,
    resume: bool = True,
    progress: bool = True,
) -> dict[str, list[SeasonResult]]:
    """Every scheduler on every training run of its agents and seeds ``0..seeds−1``; finished
    seasons are stored and reused.

    A scheduler built on trained agents is evaluated once per trained run of its algorithm
    (:meth:`CompareContext.training_runs`: one run folder, or one per training seed below
    it). In this process (``jobs == 1``) the seasons of the rules and of the agents alone run
    in one batch (:meth:`SeasonRunner.run_batch`); the MPC schedulers run season by season.

    Args:
        names: scheduler names of :data:`COMPARE_SCHEDULERS` (their inputs must exist: see
            :func:`ensure_inputs`).
        ctx: the trained inputs.
        seeds: number of noise seeds.
        weather: the season's weather (default: Lethbridge CDA 2022, or a generated season).
        config: season settings (default: EKF, forecast over ``ctx.horizon`` days).
        out_dir: output folder (``seasons/`` holds the finished seasons).
        jobs: worker processes (1: in this process).
        threads: torch threads per worker.
        resume: reuse stored seasons.
        progress: show a progress bar over the seasons.

    Returns:
        name → one :class:`SeasonResult` per (training run, seed), runs first.
    """
    for n in names:
        if n not in COMPARE_SCHEDULERS:
            raise ValueError(f"unknown scheduler {n!r}; known: {', '.join(COMPARE_SCHEDULERS)}")
    if seeds < 1 or jobs < 1:
        raise ValueError("seeds and jobs must be >= 1")
    out = Path(out_dir)
    weather = weather if weather is not None else load_evaluation_weather()
    config = config or SeasonConfig(forecast_horizon=ctx.horizon)
    if config.forecast_horizon is None:
        config = replace(config, forecast_horizon=ctx.horizon)
    config = replace(config, progress=False)
    runner_args = {"weather": weather, "config": config, "device": None}
    # (name, run folder, run index for the file name, seed); one run keeps the old names.
    plan = []
    for n in names:
        runs = scheduler_runs(n, ctx)
        for i, run in enumerate(runs):
            for s in range(seeds):
                plan.append((n, run, None if len(runs) == 1 else i, s))
    todo = [p for p in plan if not (resume and _season_path(out, p[0], p[3], p[2]).exists())]
    from tqdm.auto import tqdm

    bar = tqdm(total=len(todo), desc="seasons", disable=not progress or not todo)
    if jobs == 1 or len(todo) <= 1:
        if threads is not None:
            import torch

            torch.set_num_threads(threads)
        batch, one_by_one = [], []
        for item in todo:
            sched = _scheduler_for(item[0], item[1], ctx)
            (batch if hasattr(sched, "spawn") else one_by_one).append((item, sched))
        if batch:
            bar.set_postfix_str(f"{len(batch)} seasons in one batch")
            results = _runner(runner_args).run_batch([(s.spawn(), it[3]) for it, s in batch])
            for (it, _), res in zip(batch, results, strict=True):
                _store(res, _season_path(out, it[0], it[3], it[2]))
            bar.update(len(batch))
        for (n, run, idx, s), _ in one_by_one:
            bar.set_postfix_str(f"{n} seed {s}")
            r = None if run is None else str(run)
            _run_one(n, s, ctx, runner_args, str(out), threads, r, idx)
            bar.update(1)
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
            futures = [
                pool.submit(
                    _run_one,
                    n,
                    s,
                    ctx,
                    runner_args,
                    str(out),
                    threads,
                    None if run is None else str(run),
                    idx,
                )
                for n, run, idx, s in todo
            ]
            for fut in as_completed(futures):
                n, s, _ = fut.result()
                bar.set_postfix_str(f"{n} seed {s}")
                bar.update(1)
    bar.close()
    results: dict[str, list[SeasonResult]] = {n: [] for n in names}
    for n, _, idx, s in plan:
        with open(_season_path(out, n, s, idx), "rb") as fh:
            results[n].append(pickle.load(fh))
    return results


# ----------------------------------------------------------------------------- tables
def _stat(metrics: list[dict], key: str) -> dict[str, float | None]:
    vals = [m.get(key) for m in metrics]
    if any(v is None for v in vals):
        return {"mean": None, "std": None}
    a = np.asarray(vals, dtype=np.float64)
    return {"mean": float(a.mean()), "std": float(a.std())}


def relative_difference(a: float | None, b: float | None) -> float | None:
    """(a − b) / b in percent (``None`` when undefined).

    Examples:
        >>> round(relative_difference(0.774, 0.806), 1)
        -4.0
    """
    if a is None or b is None or b == 0:
        return None
    return 100.0 * (a - b) / b


def comparison_tables(per: dict[str, list[dict]]) -> dict[str, Any]:
    """The comparison document: every scheduler's metrics (mean, std over seeds) and, for each
    paper pair present, the relative differences, the paper's values and whether the paper's
    orderings (less water, higher IWUE for the proposed scheduler) hold."""
    schedulers = {
        n: {key: _stat(ms, key) for key, _ in COMPARE_METRICS}
        | {"seeds": len(ms), "training_runs": len({m.get("training_run") for m in ms})}
        for n, ms in per.items()
    }
    tables = {}
    for title, (a, b) in TABLE_PAIRS.items():
        if a not in per or b not in per:
            continue
        sa, sb = schedulers[a], schedulers[b]
        w_a, w_b = (
            sa["irrigation_total_sum_zones_m"]["mean"],
            sb["irrigation_total_sum_zones_m"]["mean"],
        )
        i_a, i_b = sa["iwue_paper_kg_m3"]["mean"], sb["iwue_paper_kg_m3"]["mean"]
        pa, pb = PAPER_RESULTS.get(a), PAPER_RESULTS.get(b)
        tables[title] = {
            "proposed": a,
            "baseline": b,
            "water_rel_diff_pct": relative_difference(w_a, w_b),
            "iwue_rel_diff_pct": relative_difference(i_a, i_b),
            "less_water_holds": None if w_a is None or w_b is None else bool(w_a < w_b),
            "higher_iwue_holds": None if i_a is None or i_b is None else bool(i_a > i_b),
            "paper": None
            if pa is None or pb is None
            else {
                "proposed": {"irrigation_m": pa[0], "iwue": pa[1]},
                "baseline": {"irrigation_m": pb[0], "iwue": pb[1]},
                "water_rel_diff_pct": relative_difference(pa[0], pb[0]),
                "iwue_rel_diff_pct": relative_difference(pa[1], pb[1]),
            },
        }
    return {"schedulers": schedulers, "tables": tables}


def _ms(s: dict[str, float | None], digits: int = 3) -> str:
    if s["mean"] is None:
        return "n/a"
    return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v:+.1f} %"


def format_comparison(doc: dict[str, Any], title: str = "") -> str:
    """Markdown of :func:`comparison_tables`."""
    lines = [f"# {title}".rstrip() if title else "# Scheduler comparison", ""]
    for name, t in doc["tables"].items():
        a, b = t["proposed"], t["baseline"]
        sa, sb = doc["schedulers"][a], doc["schedulers"][b]
        lines += [f"## {name}", "", f"| metric | {a} | {b} | difference | paper ({a} vs {b}) |"]
        lines.append("|---|---|---|---|---|")
        p = t["paper"]
        rows = (
            ("irrigation_total_sum_zones_m", "water_rel_diff_pct", "irrigation_m"),
            ("iwue_paper_kg_m3", "iwue_rel_diff_pct", "iwue"),
        )
        labels = dict(COMPARE_METRICS)
        for key, diff, pkey in rows:
            paper = "n/a"
            if p is not None:
                paper = f"{p['proposed'][pkey]:.3f} vs {p['baseline'][pkey]:.3f} ({_pct(p[diff])})"
            lines.append(
                f"| {labels[key]} | {_ms(sa[key])} | {_ms(sb[key])} | {_pct(t[diff])} | {paper} |"
            )
        for key in ("irrigation_mean_depth_m", "iwue_physical_kg_m3", "yield_field_kg_m2"):
            d = relative_difference(sa[key]["mean"], sb[key]["mean"])
            lines.append(f"| {labels[key]} | {_ms(sa[key])} | {_ms(sb[key])} | {_pct(d)} | |")
        hold = {True: "holds", False: "does not hold", None: "n/a"}
        lines += [
            "",
            f"Less water for {a}: {hold[t['less_water_holds']]}; higher IWUE for {a}: "
            f"{hold[t['higher_iwue_holds']]} (means over {sa['seeds']} seasons: "
            f"{sa['training_runs']} training run(s) × noise seeds).",
            "",
        ]
    lines += ["## All schedulers", ""]
    keys = [k for k, _ in COMPARE_METRICS]
    labels = dict(COMPARE_METRICS)
    lines.append("| scheduler | " + " | ".join(labels[k] for k in keys) + " |")
    lines.append("|---" * (len(keys) + 1) + "|")
    for n, s in doc["schedulers"].items():
        cells = [_ms(s[k], 1 if k == "irrigation_events" else 3) for k in keys]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_comparison(
    results: dict[str, list[SeasonResult]], out_dir: str | Path, title: str = ""
) -> dict[str, Path]:
    """Season outputs plus ``comparison.md``/``.json`` and one figure per paper pair."""
    out = Path(out_dir)
    paths = write_outputs(results, out)
    per = {n: [season_metrics(r) for r in rs] for n, rs in results.items()}
    doc = comparison_tables(per)
    doc["title"] = title
    doc["summary"] = {n: summarize(ms) for n, ms in per.items()}
    paths["comparison_json"] = out / COMPARISON_JSON
    paths["comparison_json"].write_text(json.dumps(doc, indent=2, allow_nan=False))
    paths["comparison_md"] = out / COMPARISON_MD
    paths["comparison_md"].write_text(format_comparison(doc, title))
    for i, (a, b) in enumerate(TABLE_PAIRS.values()):
        if a in results and b in results:
            p = out / f"season_table{(1, 4)[i]}.png"
            plot_seasons({a: results[a][0], b: results[b][0]}, p)
            paths[f"figure_table{(1, 4)[i]}"] = p
    return paths


# ----------------------------------------------------------------------------- CLI
def _compare(args: argparse.Namespace) -> int:
    names = args.scheduler or list(DEFAULT_COMPARE_SCHEDULERS)
    unknown = [n for n in names if n not in COMPARE_SCHEDULERS]
    if unknown:
        raise SystemExit(f"unknown scheduler(s) {unknown}; known: {', '.join(COMPARE_SCHEDULERS)}")
    config = season_config_from_args(args, SeasonConfig(forecast_horizon=args.horizon))
    ctx = CompareContext(
        runs_dir=Path(args.runs),
        surrogate_path=Path(args.surrogate) if args.surrogate else None,
        horizon=args.horizon,
        unification=args.unification,
        physics_steps_per_day=args.physics_steps_per_day,
        device=args.device,
        mpc=mpc_config_from_args(args),
    )
    train_overrides: dict[str, Any] = {}
    if args.train_config:
        from scmarl.training.cli import read_config_file

        train_overrides = read_config_file(args.train_config, "--train-config")
    if args.train_episodes is not None:
        train_overrides["episodes"] = args.train_episodes
    if args.print_config:
        from scmarl.training.cli import print_config

        print_config(
            {
                "schedulers": names,
                "season": dataclasses.asdict(config),
                "mpc": dataclasses.asdict(ctx.mpc) if ctx.mpc is not None else None,
                "context": {k: v for k, v in dataclasses.asdict(ctx).items() if k != "mpc"},
                "weather": args.weather or {"station": DEFAULT_STATION, "year": args.year},
                "allow_extreme_weather": args.allow_extreme_weather,
                "seeds": args.seeds,
                "jobs": args.jobs,
                "train_overrides": train_overrides,
                "out": args.out,
            }
        )
        return 0
    check_output_dir(args.out, "--out")
    if missing_inputs(names, ctx) and not args.no_train:
        check_output_dir(ctx.runs_dir, "--runs")
    ensure_inputs(names, ctx, train_overrides=train_overrides, allow_training=not args.no_train)
    if args.weather is not None:
        from scmarl.evaluation.cli import read_weather_file

        weather = read_weather_file(args.weather, allow_extreme=args.allow_extreme_weather)
    else:
        weather = load_evaluation_weather(DEFAULT_STATION, args.year)
    src = weather.source or weather.station
    title = f"{weather.station} {weather.start.year} ({src}), {args.seeds} seeds"
    print(f"compare: {', '.join(names)} on {title}; trained inputs from {ctx.runs_dir}")
    t0 = time.perf_counter()
    results = run_comparison(
        names,
        ctx,
        seeds=args.seeds,
        weather=weather,
        config=config,
        out_dir=args.out,
        jobs=args.jobs,
        resume=not args.fresh,
    )
    paths = write_comparison(results, args.out, title)
    print(paths["comparison_md"].read_text())
    print(f"outputs written to {args.out}/ ({time.perf_counter() - t0:.0f} s)")
    return 0


__all__ = [
    "COMPARE_SCHEDULERS",
    "DEFAULT_COMPARE_SCHEDULERS",
    "CompareContext",
    "build_scheduler",
    "comparison_tables",
    "ensure_inputs",
    "format_comparison",
    "missing_inputs",
    "run_comparison",
    "write_comparison",
]
