"""``scmarl reproduce`` as a library: every part of the reproduction, resumable.

Each part (:data:`~scmarl.reproduction.protocol.PARTS`) reads what earlier parts left in the
reproduction folder and writes ``parts/{part}.json``: its result and the inputs it rests on (the
finished training runs). A part whose JSON exists with the same inputs is not recomputed; one
whose inputs grew (more finished training seeds) is. Long parts keep their pieces as they
finish: the training runs their checkpoints (the sweep resumes them), the season parts one
stored season per file (``seasons/{part}/``). :func:`reproduce` runs the parts in order and
writes ``results.json`` and ``REPORT.md`` (:mod:`scmarl.reproduction.report`) after each, so
the folder always holds the report of what is done. docs/reproduction.md is the user's guide.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from datetime import date
from pathlib import Path
from typing import Any

from scmarl.io import atomic_write, atomic_write_text, json_safe
from scmarl.reproduction.protocol import (
    ALIGNMENT_EXPERIMENT_SEEDS,
    ALIGNMENT_EXPERIMENTS,
    GENERATED_SEASONS_SEED,
    HELDOUT_SCHEDULERS,
    PAPER_HOURS,
    PAPER_SEASON,
    UNIFICATION_RULES,
    ReproduceConfig,
    plan,
)
from scmarl.reproduction.seasons import (
    TABLE_METRICS,
    SeasonJob,
    grouped,
    metric_rows,
    run_jobs,
    use_ray,
)
from scmarl.reproduction.stats import (
    nested_bootstrap,
    paired_difference,
    verdict,
    win_share,
)
from scmarl.settings.alignment import DEFAULT_TOLERANCES as ALIGNMENT_TOLERANCES

log = logging.getLogger(__name__)

#: Sub-folders and files of the reproduction folder.
PARTS_DIR, SEASONS_DIR, FIGURES_DIR = "parts", "seasons", "figures"
ALIGNMENT_RUNS_DIR, AGENTS_DIR = "alignment_runs", "agents"
#: Alignment at or above this counts as the paper's claim ("the local agents align with the
#: coordinator"); the paper's own figure is 98.4 %.
ALIGNMENT_CLAIM_THRESHOLD = 0.95
#: Schedulers evaluated on the paper's season besides the pair of Table 1 (context rows).
TABLE1_CONTEXT = ("triggered", "centralized", "decentralized")
#: Metrics whose claimed direction the verdicts test: metric → direction of "better".
CLAIM_DIRECTIONS = {
    "irrigation_total_sum_zones_m": "negative",
    "irrigation_mean_depth_mm": "negative",
    "iwue_paper_kg_m3": "positive",
    "iwue_physical_kg_m3": "positive",
}


# ----------------------------------------------------------------------------- training runs
def finished_runs(cfg: ReproduceConfig, algo: str, runs_root: Path | None = None, **kw):
    """``{seed: run folder}`` of the finished protocol runs of ``algo``."""
    from scmarl.training.sweep.runs import inspect_run

    out = {}
    for run in plan(cfg, [algo], out=runs_root or cfg.runs_path, **kw):
        finished, _ = inspect_run(run)
        if finished:
            out[run.seed] = run.run_dir
    return out


# ----------------------------------------------------------------------------- parts
class Reproduction:
    """The parts of one reproduction folder (see the module docstring).

    Args:
        config: the settings.
        now: the clock (for tests).
    """

    def __init__(self, config: ReproduceConfig, now: Callable[[], float] = time.time):
        if config.field_csv is None:  # the runs' own field: a field file they were trained on
            found = runs_field_csv(config)
            if found is not None:
                config = replace(config, field_csv=found)
        self.cfg = config
        self.out = config.out_path
        self.now = now
        self._finished: dict[str, dict[int, Path]] = {}
        self._kept: dict[str, dict | None] = {}  # a part's stored JSON, read once per part
        self._field = None
        self._beyond_runs = None
        (self.out / PARTS_DIR).mkdir(parents=True, exist_ok=True)

    @property
    def field(self):
        """The field of every run and season (:attr:`ReproduceConfig.field_csv`, else the
        training field of the protocol's settings, Lethbridge by default)."""
        if self._field is None:
            from scmarl.training.config import DEFAULT_FIELD_SEED, training_field

            ov = self.cfg.train_overrides
            self._field = training_field(
                field_zones=ov.get("field_zones"),
                field_seed=ov.get("field_seed", DEFAULT_FIELD_SEED),
                field_csv=self.cfg.field_csv or ov.get("field_csv"),
            )
        return self._field

    # ------------------------------------------------------------------ bookkeeping
    def part_path(self, name: str) -> Path:
        return self.out / PARTS_DIR / f"{name}.json"

    def load_part(self, name: str) -> dict | None:
        """The stored result of a part (``None`` if not done)."""
        try:
            return json.loads(self.part_path(name).read_text())
        except (OSError, ValueError):
            return None

    def _done(self, name: str, inputs: Any) -> dict | None:
        part = self.load_part(name)
        if part is not None and part.get("inputs") == json_safe(inputs, str):
            return part["result"]
        return None

    def _save(self, name: str, inputs: Any, result: Any, t0: float) -> Any:
        doc = {
            "part": name,
            "inputs": json_safe(inputs, str),
            "finished_at": self.now(),
            "wall_s": time.perf_counter() - t0,
            "result": json_safe(result, str),
        }
        atomic_write_text(self.part_path(name), json.dumps(doc, indent=1))
        self._kept.pop(name, None)
        return doc["result"]

    def run_part(self, name: str) -> Any:
        """Run the part ``name`` (:data:`PARTS`) through its declaration, the one runner.

        Its inputs first (``None``: not ready, the part is skipped and ``None`` returned).
        A part kept by its inputs (:data:`KEEP_BY_INPUTS`) returns its stored result when
        ``parts/{name}.json`` holds the same inputs, else it is computed and stored. A part
        recomputed every time (:data:`KEEP_WHEN_CHANGED`: training, surrogate, agents, their
        timings; each skips what is already done) is stored when its result changed.
        """
        part = PARTS[name]
        inputs = getattr(self, part.inputs)()
        if inputs is None:
            return None
        if part.keep == KEEP_BY_INPUTS:
            done = self._done(name, inputs)
            if done is not None:
                return done
        t0 = time.perf_counter()
        result = getattr(self, part.compute)(inputs)
        if part.keep == KEEP_BY_INPUTS or self._done(name, inputs) != json_safe(result, str):
            self._save(name, inputs, result, t0)
        return result if part.keep == KEEP_WHEN_CHANGED else json_safe(result, str)

    def finished(self, algo: str) -> dict[int, Path]:
        """``{seed: run folder}`` of the finished protocol runs of ``algo`` (cached until the
        training part runs)."""
        if algo not in self._finished:
            self._finished[algo] = finished_runs(self.cfg, algo)
        return self._finished[algo]

    def seeds_of(self, *algos: str) -> list[int]:
        """Training seeds finished for every one of ``algos``."""
        sets = [set(self.finished(a)) for a in algos]
        return sorted(set.intersection(*sets)) if sets else []

    def context(self):
        from scmarl.schedulers.context import SchedulerContext

        return SchedulerContext(runs_dir=self.cfg.runs_path, field=self.field)

    # ------------------------------------------------------------------ training
    def training_inputs(self) -> dict:
        """What the training parts rest on: the protocol's training seeds."""
        return {"seeds": self.cfg.training_seeds}

    def compute_train(self, inputs: dict) -> dict:
        """Train every protocol run that is not finished (one sweep, seed-major)."""
        from scmarl.training.sweep.ray import run_sweep

        runs = plan(self.cfg)
        t0 = time.perf_counter()
        result = run_sweep(
            runs,
            self.cfg.runs_path,
            workers=self.cfg.workers,
            address=self.cfg.address,
            progress=self.cfg.progress,
        )
        self._finished.clear()
        failed = [f"{o.run.name}: {o.error}" for o in result.failed]
        return {
            "wall_s": time.perf_counter() - t0,
            "failed": failed,
            "finished": {a: sorted(self.finished(a)) for a in self.cfg.algos},
        }

    def compute_surrogate(self, inputs: dict) -> dict:
        """The per-zone LSTM surrogates (trained once, default settings)."""
        ctx = self.context()
        path = ctx.surrogate_file
        if not path.exists():
            from scmarl.settings.surrogate import SurrogateConfig
            from scmarl.surrogate import train_surrogate

            train_surrogate(SurrogateConfig(), field=self.field, out_dir=path.parent)
        metrics = path.parent / "metrics.json"
        return {"path": str(path), "metrics": json.loads(metrics.read_text())}

    def compute_agents(self, inputs: dict) -> dict:
        """The finished runs' trained agents alone (no optimiser state or metric history), in
        run folders that :func:`~scmarl.training.load_trained_agents` reads, under
        ``agents/{algo}/seed_{s}``: small enough to keep with the results. The beyond part's
        runs go the same way to ``beyond_agents/`` (same layout as ``beyond_runs/``)."""
        out: dict[str, Any] = {}
        for algo in self.cfg.algos:
            for seed, run in sorted(self.finished(algo).items()):
                dest = self.out / AGENTS_DIR / algo / run.name
                out.setdefault(algo, {})[seed] = keep_agents(run, dest)
        from scmarl.reproduction.beyond import BEYOND_AGENTS_DIR
        from scmarl.reproduction.protocol import BEYOND_METHODS

        runs = self.beyond_runs()
        for label in self.cfg.beyond_methods:
            if BEYOND_METHODS[label].algo is None:
                continue
            for seed, run in sorted(runs.finished(label).items()):
                dest = self.out / BEYOND_AGENTS_DIR / run.relative_to(runs.root)
                out.setdefault("beyond", {}).setdefault(label, {})[seed] = keep_agents(run, dest)
        return out

    # ------------------------------------------------------------------ curves and Table 2
    def curves_inputs(self) -> dict:
        """The finished training seeds of the agents with learning curves."""
        return {a: sorted(self.finished(a)) for a in ("scmarl", "dmarl", "centralized")}

    def compute_curves(self, inputs: dict) -> dict:
        """Learning curves per group: mean ± 95 % t-interval over training seeds."""
        from scmarl.reproduction.report import plot_learning_curves
        from scmarl.training.sweep.summary import t_interval

        curves: dict[str, dict] = {}
        for algo, seeds in inputs.items():
            runs = self.finished(algo)
            hist = [_rewards(runs[s]) for s in seeds]
            if not hist:
                continue
            groups = sorted(set.intersection(*(set(h) for h in hist)))
            curves[algo] = {}
            for g in groups:
                n = min(len(h[g]) for h in hist)
                episodes = [hist[0][g][i][0] for i in range(n)]
                rows = [[h[g][i][1] for h in hist] for i in range(n)]
                stats = [t_interval(r) for r in rows]
                curves[algo][g] = {
                    "episodes": episodes,
                    "mean": [m for m, _ in stats],
                    "half_width": [h for _, h in stats],
                    "seeds": len(hist),
                }
        figures = plot_learning_curves(curves, self.out / FIGURES_DIR)
        return {"curves": curves, "figures": figures}

    def compute_table2(self, inputs: dict) -> dict:
        """Wall time per training run (runs trained in one task from update 0)."""
        from scmarl.training.sweep.runs import trained_wall_s
        from scmarl.training.sweep.summary import t_interval

        out = {}
        kept = (self.load_part("table2") or {}).get("result") or {}
        for algo in self.cfg.algos:
            walls = [
                w for p in self.finished(algo).values() if (w := trained_wall_s(p)) is not None
            ]
            if not walls:
                # runs restored from kept agents have no run record: keep the stored timing
                if algo in kept:
                    out[algo] = kept[algo]
                continue
            mean, half = t_interval([w / 60.0 for w in walls])
            out[algo] = {
                "minutes_per_run": mean,
                "ci95_half_width": half,
                "runs_timed": len(walls),
                "paper_hours": PAPER_HOURS.get(algo),
                "speedup_vs_paper": (
                    PAPER_HOURS[algo] * 60.0 / mean if algo in PAPER_HOURS and mean else None
                ),
            }
        return out

    # ------------------------------------------------------------------ seasons
    def _paper_weather(self):
        from scmarl.evaluation.season import load_evaluation_weather

        return {season_key(PAPER_SEASON): load_evaluation_weather(*PAPER_SEASON)}

    def _agent_jobs(
        self, names, seeds: Sequence[int], noise: int, weather_key: str, labels=None
    ) -> list[SeasonJob]:
        from scmarl.schedulers.registry import scheduler_entry

        jobs = []
        for name in names:
            entry = scheduler_entry(name)
            algo = entry.training_algo
            for rule in labels.get(name, [None]) if labels else [None]:
                label = name if rule is None else f"{name}[{rule}]"
                if algo is None:
                    jobs += [
                        SeasonJob(label, name, None, None, n, weather_key) for n in range(noise)
                    ]
                    continue
                runs = self.finished(algo)
                for s in seeds:
                    for n in range(noise):
                        jobs.append(SeasonJob(label, name, runs[s], s, n, weather_key, rule))
        return jobs

    def table1_inputs(self) -> dict | None:
        """The seeds of SCMARL and DMARL (both finished) and of the context rows."""
        seeds = self.seeds_of("scmarl", "dmarl")
        if len(seeds) < self.cfg.min_training_seeds:
            return None
        return {
            "seeds": seeds,
            "context": {n: self._seeds_for(n) for n in TABLE1_CONTEXT},
            "noise": self.cfg.noise_seeds,
            "days": self.cfg.season_days,
        }

    def compute_table1(self, inputs: dict) -> dict:
        """Table 1: SCMARL vs DMARL on the paper's season (+ context rows)."""
        names = ("scmarl", "dmarl", *TABLE1_CONTEXT)
        weathers = self._paper_weather()
        wk = next(iter(weathers))
        jobs = self._agent_jobs(names[:2], inputs["seeds"], self.cfg.noise_seeds, wk)
        for n in TABLE1_CONTEXT:
            jobs += self._agent_jobs([n], inputs["context"][n], self.cfg.noise_seeds, wk)
        rows = self._run(jobs, weathers, "table1", inputs)
        result = pair_table(rows, "scmarl", "dmarl", names)
        result["rows"] = rows
        return result

    def _seeds_for(self, scheduler: str) -> list[int]:
        from scmarl.schedulers.registry import scheduler_entry

        algo = scheduler_entry(scheduler).training_algo
        return [] if algo is None else sorted(self.finished(algo))

    def season_config(self):
        """The closed-loop settings of every season (EKF, 14-day forecasts)."""
        from scmarl.settings.season import SeasonConfig

        return SeasonConfig(forecast_horizon=self.context().horizon, n_days=self.cfg.season_days)

    def season_dir(self, part: str) -> Path:
        """The folder of a part's stored seasons. Shortened seasons (``season_days``) have
        their own, so a season file is never read back under another season length."""
        days = self.cfg.season_days
        return self.out / SEASONS_DIR / (part if days is None else f"{part}_{days}days")

    def _run(self, jobs, weathers, part: str, inputs: dict, config=None) -> list[dict]:
        """The rows of ``jobs``: a stored season's file first, else the row the part's JSON
        already holds (:meth:`kept_rows`), else the season is run. A row re-read from its file
        keeps what its kept row adds to the metrics (the beyond part's schedule cost)."""
        store = self.season_dir(part)
        kept = self.kept_rows(part, inputs)
        todo = [j for j in jobs if (store / j.file_name()).exists() or row_key(j) not in kept]
        results = run_jobs(
            todo,
            weathers,
            self.context(),
            store,
            config=config or self.season_config(),
            progress=self.cfg.progress,
            desc=part,
            workers=self.cfg.season_workers,
            address=self.cfg.address,
        )
        fresh = dict(zip(map(row_key, todo), metric_rows(todo, results), strict=True))
        for key, row in fresh.items():
            row.update({k: v for k, v in kept.get(key, {}).items() if k not in row})
        return [fresh[row_key(j)] if row_key(j) in fresh else kept[row_key(j)] for j in jobs]

    def kept_rows(self, part: str, inputs: dict) -> dict[tuple, dict]:
        """The season rows in ``parts/{part}.json``, by :func:`row_key`, if that JSON was
        computed with the same settings as ``inputs``: only the keys that grow (training
        seeds, noise seeds, seasons) may differ.

        So a folder whose season files are gone (one restored from the repository's
        ``benchmarks/reproduction``) resumes a grown part without running its old seasons
        again. A row is trusted exactly as a stored season file is: both rest on the runs and
        surrogate in the folder, so replacing those means deleting the parts that used them.
        """
        # the held-out and generated parts ask once per season: read their JSON once
        if part not in self._kept:
            self._kept[part] = self.load_part(part)
        old = self._kept[part]
        if old is None:
            return {}
        fixed_old = {k: v for k, v in old["inputs"].items() if k not in GROWING_INPUTS}
        fixed_new = {k: v for k, v in json_safe(inputs, str).items() if k not in GROWING_INPUTS}
        if fixed_old != fixed_new:
            return {}
        return {row_key(r): r for r in old["result"].get("rows", [])}

    def table4_inputs(self) -> dict | None:
        """The seeds of SCMARL and the decentralized agents (both finished), with a surrogate."""
        seeds = self.seeds_of("scmarl", "decentralized")
        if len(seeds) < self.cfg.min_training_seeds or not self.context().surrogate_file.exists():
            return None
        return {"seeds": seeds, "noise": self.cfg.mpc_noise_seeds, "days": self.cfg.season_days}

    def compute_table4(self, inputs: dict) -> dict:
        """Table 4: SCMARL + MPC vs LB-MA-MPC (majority, any, all)."""
        seeds = inputs["seeds"]
        weathers = self._paper_weather()
        wk = next(iter(weathers))
        noise = self.cfg.mpc_noise_seeds
        jobs = self._agent_jobs(["scmarl+mpc"], seeds, noise, wk)
        jobs += self._agent_jobs(
            ["lb-ma-mpc"], seeds, noise, wk, labels={"lb-ma-mpc": list(UNIFICATION_RULES)}
        )
        rows = self._run(jobs, weathers, "table4", inputs)
        labels = ("scmarl+mpc", *(f"lb-ma-mpc[{r}]" for r in UNIFICATION_RULES))
        result = pair_table(rows, "scmarl+mpc", f"lb-ma-mpc[{UNIFICATION_RULES[0]}]", labels)
        result["against_rules"] = {
            r: pair_table(rows, "scmarl+mpc", f"lb-ma-mpc[{r}]", ())["comparison"]
            for r in UNIFICATION_RULES
        }
        result["rows"] = rows
        return result

    # ------------------------------------------------------------------ alignment
    def table3_inputs(self) -> dict | None:
        """The finished seeds of the agents whose alignment is measured."""
        seeds = {a: sorted(self.finished(a)) for a in ("scmarl", "dmarl", "centralized")}
        if len(seeds["scmarl"]) < self.cfg.min_training_seeds:
            return None
        return {"seeds": seeds, "states": self.cfg.alignment_states}

    def compute_table3(self, inputs: dict) -> dict:
        """Table 3: alignment over random states, per training seed."""
        from scmarl.evaluation.alignment import AlignmentConfig, evaluate_alignment

        seeds = inputs["seeds"]
        acfg = AlignmentConfig(n_states=self.cfg.alignment_states, tolerances=ALIGNMENT_TOLERANCES)
        out: dict[str, Any] = {"alignment": {}, "per_seed": {}}
        for algo, ss in seeds.items():
            runs = self.finished(algo)
            per = {s: alignment_record(evaluate_alignment(runs[s], acfg)) for s in ss}
            out["per_seed"][algo] = per
            if per:
                out["alignment"][algo] = alignment_summary(per)
        if "scmarl" in out["alignment"]:
            est = out["alignment"]["scmarl"]["u_min"]["estimate"]
            out["verdict"] = verdict(
                _estimate(est), "positive", threshold=ALIGNMENT_CLAIM_THRESHOLD
            )
        return out

    def _alignment_plans(self) -> dict:
        """The retraining runs of each alignment experiment."""
        root = self.out / ALIGNMENT_RUNS_DIR
        seeds = list(ALIGNMENT_EXPERIMENT_SEEDS)
        return {
            name: plan(self.cfg, ["scmarl"], seeds, out=root / name, base=dict(fields))
            for name, fields in ALIGNMENT_EXPERIMENTS.items()
        }

    def _alignment_runs(self) -> tuple[dict, dict, dict]:
        """(experiment → its finished runs, experiment → its stored evaluation kept, the
        stored part's experiment seeds). An experiment none of whose runs is here (a folder
        restored from the kept results, which hold no retraining runs) keeps its stored
        evaluation rather than losing it."""
        from scmarl.training.sweep.runs import inspect_run

        trained = {
            n: [r for r in rs if inspect_run(r)[0]] for n, rs in self._alignment_plans().items()
        }
        stored = self.load_part("alignment")
        old = stored["result"]["experiments"] if stored else {}
        old_seeds = stored["inputs"]["experiments"] if stored else {}
        kept = {n: old[n] for n, rs in trained.items() if not rs and old.get(n, {}).get("per_seed")}
        return trained, kept, old_seeds

    def alignment_inputs(self) -> dict:
        """The alignment experiments' finished runs (retrained first when the ``train`` part
        is asked for) and the protocol runs diagnosed."""
        if "train" in self.cfg.parts:
            from scmarl.training.sweep.ray import run_sweep

            todo = [r for runs in self._alignment_plans().values() for r in runs]
            root = self.out / ALIGNMENT_RUNS_DIR
            run_sweep(
                todo,
                root,
                workers=self.cfg.workers,
                address=self.cfg.address,
                progress=self.cfg.progress,
            )
        trained, kept, old_seeds = self._alignment_runs()
        return {
            "experiments": {
                n: old_seeds[n] if n in kept else [r.seed for r in rs] for n, rs in trained.items()
            },
            "baseline": sorted(self.finished("scmarl")),
            "diagnosed_dmarl": sorted(self.finished("dmarl")),
        }

    def compute_alignment(self, inputs: dict) -> dict:
        """Why alignment is low: evaluation-only diagnostics of the protocol's runs, and
        retrainings that each change one candidate cause (:data:`ALIGNMENT_EXPERIMENTS`)."""
        from scmarl.evaluation.alignment import AlignmentConfig, evaluate_alignment

        seeds = list(ALIGNMENT_EXPERIMENT_SEEDS)
        acfg = AlignmentConfig(n_states=self.cfg.alignment_states, tolerances=ALIGNMENT_TOLERANCES)
        base_runs, dmarl = self.finished("scmarl"), self.finished("dmarl")
        trained, kept, _ = self._alignment_runs()
        result: dict[str, Any] = {"experiments": {}, "seeds": seeds}
        result["experiments"]["paper profile (baseline)"] = {
            "changed": {},
            "per_seed": {
                s: alignment_record(evaluate_alignment(base_runs[s], acfg))
                for s in seeds
                if s in base_runs
            },
        }
        for name, runs in trained.items():
            if name in kept:
                result["experiments"][name] = kept[name]
                continue
            per = {r.seed: alignment_record(evaluate_alignment(r.run_dir, acfg)) for r in runs}
            result["experiments"][name] = {"changed": ALIGNMENT_EXPERIMENTS[name], "per_seed": per}
        for exp in result["experiments"].values():
            if exp["per_seed"]:
                exp["summary"] = alignment_summary(exp["per_seed"])
        from scmarl.evaluation.alignment_study import study_runs

        # the diagnostics need no retraining: every finished protocol seed of both algorithms
        dirs = [base_runs[s] for s in sorted(base_runs)] + [dmarl[s] for s in sorted(dmarl)]
        result["diagnostics"] = study_runs(dirs)
        return result

    # ------------------------------------------------------------------ beyond the paper
    def heldout_inputs(self) -> dict | None:
        """The seeds of every held-out scheduler, the noise seeds and the seasons."""
        seeds = {n: self._seeds_for(n) for n in HELDOUT_SCHEDULERS}
        if len(seeds["scmarl"]) < self.cfg.min_training_seeds:
            return None
        return {
            "seeds": seeds,
            "noise": self.cfg.heldout_noise_seeds,
            "seasons": self.cfg.heldout_seasons,
            "days": self.cfg.season_days,
        }

    def compute_heldout(self, inputs: dict) -> dict:
        """Every non-MPC scheduler on every held-out season."""
        from scmarl.evaluation.season import load_evaluation_weather

        seeds = inputs["seeds"]
        rows = []
        for station, year in self.cfg.heldout_seasons:
            key = season_key((station, year))
            weathers = {key: load_evaluation_weather(station, year)}
            jobs = []
            for n in HELDOUT_SCHEDULERS:
                jobs += self._agent_jobs([n], seeds[n], self.cfg.heldout_noise_seeds, key)
            rows += self._run(jobs, weathers, "heldout", inputs)
        result = {"seasons": {}, "pooled": {}, "rows": rows}
        for station, year in self.cfg.heldout_seasons:
            key = season_key((station, year))
            result["seasons"][key] = {
                n: metric_estimates(rows, n, weather=key) for n in HELDOUT_SCHEDULERS
            }
        result["pooled"] = {n: pooled_estimates(rows, n) for n in HELDOUT_SCHEDULERS}
        # SCMARL − DMARL over all held-out seasons: per training seed, one value per season
        pair = pair_table(rows, "scmarl", "dmarl", ())
        result["comparison"], result["pair"] = pair["comparison"], pair["pair"]
        return result

    def generated_inputs(self) -> dict | None:
        """The seeds of every held-out scheduler and the number of generated seasons."""
        n = self.cfg.generated_seasons
        seeds = {s: self._seeds_for(s) for s in HELDOUT_SCHEDULERS}
        if n == 0 or len(seeds["scmarl"]) < self.cfg.min_training_seeds:
            return None
        return {
            "seeds": seeds,
            "seasons": n,
            "seed": GENERATED_SEASONS_SEED,
            "days": self.cfg.season_days,
        }

    def compute_generated(self, inputs: dict) -> dict:
        """Generated seasons: season k with every scheduler's training seed k mod n."""
        n, seeds = inputs["seasons"], inputs["seeds"]
        weathers = generated_weathers(n)
        rows = []
        for k, (key, w) in enumerate(weathers.items()):
            jobs = []
            for name in HELDOUT_SCHEDULERS:
                ss = seeds[name]
                pick = [ss[k % len(ss)]] if ss else []
                jobs += self._agent_jobs([name], pick, 1, key)
            rows += self._run(jobs, {key: w}, "generated", inputs)
        result = {
            "schedulers": {s: pooled_estimates(rows, s) for s in HELDOUT_SCHEDULERS},
            "rows": rows,
        }
        return result

    def oracle_inputs(self) -> dict | None:
        """The stored Table 1 and held-out parts (their inputs), the seasons, the noise seeds."""
        table1, heldout = self.load_part("table1"), self.load_part("heldout")
        if table1 is None or heldout is None:
            return None
        return {
            "table1": table1["inputs"],
            "heldout": heldout["inputs"],
            "seasons": self.cfg.oracle_seasons,
            "noise": self.cfg.noise_seeds,
        }

    def solve_oracles(self, seasons: Sequence[tuple[Any, Any]]) -> int:
        """:func:`solve_oracles` of ``(season, weather)`` pairs into ``seasons/oracle`` with
        this reproduction's settings and season workers."""
        return solve_oracles(
            seasons,
            self.season_dir("oracle"),
            self.season_config(),
            range(self.cfg.noise_seeds),
            field=self.field,
            workers=self.cfg.season_workers,
            address=self.cfg.address,
        )

    def compute_oracle(self, inputs: dict) -> dict:
        """The perfect-information oracle on ``config.oracle_seasons``, and every scheduler's
        gap to it (the schedulers' seasons from Table 1 and the held-out part)."""
        table1, heldout = self.load_part("table1"), self.load_part("heldout")
        rows = table1["result"]["rows"] + heldout["result"]["rows"]
        result = {}
        self.solve_oracles([(s, None) for s in self.cfg.oracle_seasons])
        for season in self.cfg.oracle_seasons:
            key = season_key(season)
            solved = oracle_season(
                season,
                self.season_dir("oracle"),
                self.season_config(),
                range(self.cfg.noise_seeds),
                field=self.field,
            )
            costs = self.schedule_costs(season, rows)
            per = {}
            for label in sorted({r["label"] for r in rows if r["weather"] == key}):
                mine = [r for r in rows if r["weather"] == key and r["label"] == label]
                per[label] = gaps_to_oracle(solved["metrics"], mine)
                cost, n_costed = costs.get(label, (None, 0))
                ref = solved["summary"]["cost"]
                per[label]["gap_cost"] = None if cost is None else cost - ref
                per[label]["cost_seasons"] = n_costed
                rel = None if cost is None or ref == 0 else (cost - ref) / ref
                per[label]["gap_cost_relative"] = rel
            result[key] = {"oracle": solved, "schedulers": per}
        from scmarl.reproduction.report import oracle_by_season, plot_oracle_gaps

        plot_oracle_gaps(oracle_by_season(result), self.out / FIGURES_DIR)
        return result

    # ------------------------------------------------------------------ beyond
    def beyond_runs(self):
        """The beyond methods' runs (:class:`~scmarl.reproduction.beyond.BeyondRuns`, one per
        folder: it caches which runs are finished until it trains)."""
        if self._beyond_runs is None:
            from scmarl.reproduction.beyond import BeyondRuns

            self._beyond_runs = BeyondRuns(self)
        return self._beyond_runs

    def beyond_inputs(self) -> dict | None:
        """The beyond methods' finished seeds (trained first when the ``train`` part is asked
        for), paper SCMARL's (the protocol's seeds below ``beyond_seeds``), the seasons."""
        from scmarl.reproduction.beyond import BASELINE, RULE
        from scmarl.reproduction.protocol import BEYOND_METHODS

        learned = [m for m in self.cfg.beyond_methods if BEYOND_METHODS[m].algo is not None]
        runs = self.beyond_runs()
        if "train" in self.cfg.parts:
            runs.train(learned)
        base = [s for s in self._seeds_for(BASELINE) if s < self.cfg.beyond_seeds]
        if not base:
            return None
        seeds: dict[str, list] = {BASELINE: base, RULE: [None]}
        for m in self.cfg.beyond_methods:
            seeds[m] = sorted(runs.finished(m)) if m in learned else [None]
        return {
            "seeds": seeds,
            "seasons": {
                "heldout": [list(s) for s in self.cfg.heldout_seasons],
                "generated": self.cfg.beyond_generated,
            },
            "generated_seed": GENERATED_SEASONS_SEED,
            "noise": self.cfg.heldout_noise_seeds,
            "days": self.cfg.season_days,
        }

    def _beyond_job_runs(self, label: str) -> dict:
        from scmarl.reproduction.beyond import BASELINE

        if label == BASELINE:
            return self.finished(BASELINE)
        return self.beyond_runs().finished(label)

    def _beyond_jobs(self, label: str, seeds: Sequence, noise: int, key: str) -> list[SeasonJob]:
        from scmarl.reproduction.protocol import BEYOND_METHODS

        name = BEYOND_METHODS[label].scheduler if label in BEYOND_METHODS else label
        if seeds == [None]:
            return [SeasonJob(label, name, None, None, n, key) for n in range(noise)]
        runs = self._beyond_job_runs(label)
        return [SeasonJob(label, name, runs[s], s, n, key) for s in seeds for n in range(noise)]

    def compute_beyond(self, inputs: dict) -> dict:
        """Every beyond method, paper SCMARL and the triggered rule on the held-out seasons
        (every training seed) and the generated ones (round robin over training seeds), each
        schedule scored against the oracle of its season (:mod:`scmarl.reproduction.beyond`)."""
        from scmarl.control.season_model import SeasonZoneModel
        from scmarl.evaluation.season import SeasonRunner, load_evaluation_weather
        from scmarl.reproduction import beyond as by
        from scmarl.reproduction.protocol import BEYOND_METHODS
        from scmarl.reproduction.report import plot_beyond

        seeds, noise = inputs["seeds"], inputs["noise"]
        store = self.season_dir("beyond")
        seasons: dict[str, Any] = {
            season_key(s): (s, None) for s in map(tuple, inputs["seasons"]["heldout"])
        }
        n_gen = inputs["seasons"]["generated"]
        generated: dict[str, int] = {}  # key → its index k (training seed k mod n)
        if n_gen:
            for k, (key, w) in enumerate(generated_weathers(n_gen).items()):
                seasons[key] = (key, w)
                generated[key] = k
        rows: list[dict] = []
        oracles: dict[str, dict] = {}
        self.solve_oracles(list(seasons.values()))
        weathers: dict[str, Any] = {}
        jobs: dict[str, list[SeasonJob]] = {}
        for key, (season, w) in seasons.items():
            weathers[key] = w if w is not None else load_evaluation_weather(*season)
            oracles[key] = oracle_season(
                season,
                self.season_dir("oracle"),
                self.season_config(),
                range(self.cfg.noise_seeds),
                field=self.field,
                weather=w,
            )
            jobs[key] = []
            for label, ss in seeds.items():
                if key in generated and not _on_generated(label):
                    continue
                if key in generated and ss != [None]:
                    ss = [ss[generated[key] % len(ss)]] if ss else []
                n = noise if key not in generated else 1
                jobs[key] += self._beyond_jobs(label, ss, n, key)
        # Every season's jobs in one call, so that season workers share them out.
        every = [j for js in jobs.values() for j in js]
        all_rows = self._run(every, weathers, "beyond", inputs)
        at = 0
        for key, season_jobs in jobs.items():
            part_rows = all_rows[at : at + len(season_jobs)]
            at += len(season_jobs)
            if any(r.get(by.COST_KEY) is None for r in part_rows):
                runner = SeasonRunner(
                    field=self.field, weather=weathers[key], config=self.season_config()
                )
                by.add_costs(part_rows, season_jobs, store, SeasonZoneModel.from_runner(runner))
            rows += part_rows
        held = {k: v for k, v in oracles.items() if k not in generated}
        gen = {k: v for k, v in oracles.items() if k in generated}
        learned = [m for m in seeds if BEYOND_METHODS.get(m, None) and BEYOND_METHODS[m].algo]
        result: dict[str, Any] = {}
        for name, orc in (("heldout", held), ("generated", gen)):
            if not orc:
                continue
            per = by.per_season([r for r in rows if r["weather"] in orc], orc)
            summary = by.summarise(per)
            result[name] = {
                "schedulers": summary,
                "target": by.target_check(summary, learned),
                "seasons": per,
                "oracle_events_mean": sum(o["summary"]["n_events"] for o in orc.values())
                / len(orc),
            }
        result["training"] = {m: self.beyond_runs().training_minutes(m) for m in learned}
        result["training"][by.BASELINE] = (
            (self.load_part("table2") or {}).get("result", {}).get(by.BASELINE)
        )
        first = {lb: self._beyond_jobs(lb, ss[:1], 1, "t")[0] for lb, ss in seeds.items() if ss}
        timed = {lb: (j.scheduler, j.run) for lb, j in first.items() if lb != by.RULE}
        if self.cfg.heldout_seasons:
            result["decision_time"] = by.decision_times(
                self, timed, self.cfg.heldout_seasons[0], rows
            )
        result["seeds"] = seeds
        result["figure"] = plot_beyond(result, self.out / FIGURES_DIR)
        result["rows"] = rows
        return result

    def schedule_costs(self, season, rows: Sequence[dict]) -> dict[str, tuple[float, int]]:
        """Each scheduler's mean cost on the oracle's objective and model (the applied
        schedules of its stored seasons of this season, noise-free) and the number of stored
        seasons it rests on, by label. A row whose season file is gone (a kept row, see
        :meth:`kept_rows`) has no schedule to score."""
        from scmarl.control.season_model import SeasonZoneModel
        from scmarl.control.season_search import schedule_cost
        from scmarl.evaluation.compare import load_stored_season
        from scmarl.evaluation.season import SeasonRunner, load_evaluation_weather

        key = season_key(season)
        runner = SeasonRunner(
            field=self.field, weather=load_evaluation_weather(*season), config=self.season_config()
        )
        model = SeasonZoneModel.from_runner(runner)
        per: dict[str, list[float]] = {}
        for r in rows:
            if r["weather"] != key:
                continue
            job = SeasonJob(r["label"], r["label"], None, r["training_seed"], r["noise_seed"], key)
            found = [self.season_dir(p) / job.file_name() for p in ("table1", "heldout")]
            path = next((p for p in found if p.exists()), None)
            if path is None:
                continue
            res = load_stored_season(path)
            per.setdefault(r["label"], []).append(
                schedule_cost(model, res.decision, res.irrigation_mm)
            )
        return {label: (sum(v) / len(v), len(v)) for label, v in per.items()}


def _on_generated(label: str) -> bool:
    """Whether the beyond part runs ``label`` on its generated seasons."""
    from scmarl.reproduction.protocol import BEYOND_METHODS

    return label not in BEYOND_METHODS or BEYOND_METHODS[label].generated


def keep_agents(run: Path, dest: Path) -> dict:
    """Copy ``run``'s trained agents alone (each checkpoint's agents, settings and final update;
    no optimiser state or metric history) to ``dest``, a run folder that
    :func:`~scmarl.training.load_trained_agents` reads, with the run's settings, its field file's
    copy, the sweep's timing record and a BC run's record (which marks it finished); return its
    path and size."""
    from scmarl.training.checkpoint import load_checkpoint, save_checkpoint
    from scmarl.training.imitation import IMITATION_FILE
    from scmarl.training.sweep.runs import RUN_RECORD_FILE
    from scmarl.training.trainer import CHECKPOINT_FILE, CONFIG_FILE, FIELD_FILE

    kept_files = (CONFIG_FILE, FIELD_FILE, RUN_RECORD_FILE, IMITATION_FILE)

    def keep(src: Path, dst: Path) -> None:
        dst.mkdir(parents=True, exist_ok=True)
        for name in kept_files:
            if (src / name).is_file():
                data = (src / name).read_bytes()
                atomic_write(dst / name, lambda p, data=data: p.write_bytes(data))

    for ckpt_file in sorted(run.rglob(CHECKPOINT_FILE)):
        unit = ckpt_file.parent.parent
        target = dest / unit.relative_to(run)
        if not (target / CHECKPOINT_FILE).exists():
            ckpt = load_checkpoint(ckpt_file, map_location="cpu")
            (target / CHECKPOINT_FILE).parent.mkdir(parents=True, exist_ok=True)
            save_checkpoint(
                target / CHECKPOINT_FILE,
                update=ckpt["update"],
                config=ckpt["config"],
                agents=ckpt["agents"],
                history=(ckpt.get("history") or [])[-1:],
            )
        keep(unit, target)
    if any((run / n).is_file() for n in kept_files):
        keep(run, dest)
    size = sum(f.stat().st_size for f in dest.rglob("*") if f.is_file())
    return {"path": str(dest), "bytes": size}


def oracle_season(
    season, store_dir: Path, config, noise_seeds: Sequence[int], *, field=None, weather=None
) -> dict:
    """Solve the oracle of one season on ``field`` (default Lethbridge; or read it from
    ``store_dir``), replay its schedule through the closed loop on ``noise_seeds``, and return
    its summary and mean metrics.

    ``season`` is a ``(station, year)`` of the weather data, or, with ``weather`` (a weather
    series: a generated season), that season's key.
    """
    import torch

    from scmarl.evaluation.oracle import evaluate_oracle, solve_oracle
    from scmarl.evaluation.season import load_evaluation_weather

    key = season if weather is not None else season_key(season)
    store = Path(store_dir)
    store.mkdir(parents=True, exist_ok=True)
    path = store / f"{key}.json"
    if path.exists():
        return json.loads(path.read_text())
    weather = weather if weather is not None else load_evaluation_weather(*season)
    t0 = time.perf_counter()
    res = solve_oracle(field, weather=weather, config=config)
    solve_s = time.perf_counter() - t0
    seasons = evaluate_oracle(res, field, weather=weather, config=config, seeds=list(noise_seeds))
    jobs = [SeasonJob("oracle", "oracle", None, None, int(n), key) for n in noise_seeds]
    rows = metric_rows(jobs, seasons)
    doc = {
        "season": key,
        "summary": {
            "cost": res.cost,
            "relaxed_cost": res.relaxed_cost,
            "optimality_gap": res.optimality_gap,
            "tracking_gap": res.tracking_gap,
            "n_events": res.n_events,
            "irrigation_mean_depth_mm": res.irrigation_mean_depth_mm,
            "start": res.start_name,
            "moves_tried": res.moves_tried,
            "moves_accepted": res.moves_accepted,
            "solve_s": solve_s,
        },
        "metrics": {m: _mean([r[m] for r in rows]) for m in TABLE_METRICS},
        "decisions": torch.as_tensor(res.decisions).int().tolist(),
        "amounts_mm": torch.as_tensor(res.amounts_mm).tolist(),
    }
    atomic_write_text(path, json.dumps(json_safe(doc, str)))
    return doc


def _oracle_task(season, store_dir, config, noise_seeds, field, weather) -> str:
    """One season's oracle in a Ray worker (one CPU: one torch thread)."""
    import torch

    torch.set_num_threads(1)
    oracle_season(season, store_dir, config, noise_seeds, field=field, weather=weather)
    return str(season)


def solve_oracles(
    seasons: Sequence[tuple[Any, Any]],
    store_dir: Path,
    config,
    noise_seeds: Sequence[int],
    *,
    field=None,
    workers: int = 1,
    address: str | None = None,
) -> int:
    """Solve the unsolved oracles of ``seasons`` (``(season, weather)`` pairs as
    :func:`oracle_season` takes them) as Ray tasks, ``workers`` at a time; with one worker, or
    one season to solve, nothing is done here (:func:`oracle_season` solves them as they are
    read). Each task writes its season's file as it ends; a failure is raised after the
    others have ended. Returns the number of seasons solved."""
    store = Path(store_dir).resolve()
    todo = [
        (s, w)
        for s, w in seasons
        if not (store / f"{s if w is not None else season_key(s)}.json").exists()
    ]
    if len(todo) < 2 or not use_ray(workers, address):
        return 0
    import ray

    from scmarl.training.sweep.ray import init_ray, tasks_guard

    owned = not ray.is_initialized()
    if owned:
        init_ray(workers=workers, address=address)
    task = ray.remote(num_cpus=1, max_retries=0)(_oracle_task)
    noise = [int(n) for n in noise_seeds]
    pending = {task.remote(s, store, config, noise, field, w) for s, w in todo}
    errors = []
    with tasks_guard(ray, pending, owned):
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            pending.discard(ready[0])
            try:
                ray.get(ready[0])
            except ray.exceptions.RayError as err:
                errors.append(str(err).strip().splitlines()[-1])
    if errors:
        raise RuntimeError(
            f"{len(errors)} of {len(todo)} oracle solves failed (the others are stored): "
            + "; ".join(errors[:3])
        )
    return len(todo)


#: How a gap to the oracle is named: gap key → the reproduction's metric (scheduler − oracle).
ORACLE_GAPS = {
    "gap_irrigation_mm": "irrigation_mean_depth_mm",
    "gap_irrigation_sum_zones_m": "irrigation_total_sum_zones_m",
    "gap_irrigation_events": "irrigation_events",
    "gap_yield_kg_m2": "yield_field_kg_m2",
    "gap_iwue_paper_kg_m3": "iwue_paper_kg_m3",
    "gap_iwue_physical_kg_m3": "iwue_physical_kg_m3",
    "gap_band_violation": "band_violation_integral_total",
    "gap_zone_days_below_band": "zone_days_below_band",
}
#: Also reported: ``gap_cost`` (the scheduler's applied schedule scored on the oracle's
#: objective and noise-free model, minus the oracle's cost), ``gap_cost_relative`` and
#: ``cost_seasons`` (the stored seasons the cost is the mean of).


def gaps_to_oracle(oracle_metrics: dict, rows: Sequence[dict]) -> dict:
    """Scheduler − oracle for each of :data:`ORACLE_GAPS`, from the scheduler's season rows
    (the mean over its training and noise seeds) and the oracle's mean metrics."""
    out = {}
    for gap, metric in ORACLE_GAPS.items():
        mine = _mean([r[metric] for r in rows])
        ref = oracle_metrics.get(metric)
        out[gap] = None if mine is None or ref is None else mine - ref
    out["seasons"] = len(rows)
    return out


# ----------------------------------------------------------------------------- helpers
#: Inputs of a season part that only grow (more training seeds, noise seeds or seasons): a
#: part's kept rows stay valid when these change and nothing else does.
GROWING_INPUTS = ("seeds", "context", "noise", "seasons")


def row_key(job_or_row: SeasonJob | dict) -> tuple:
    """``(label, training seed, noise seed, weather)``: what identifies a season's row."""
    if isinstance(job_or_row, SeasonJob):
        j = job_or_row
        return (j.label, j.training_seed, j.noise_seed, j.weather_key)
    r = job_or_row
    return (r["label"], r["training_seed"], r["noise_seed"], r["weather"])


def season_key(season: tuple[str, int]) -> str:
    """``("lethbridge_cda", 2022)`` → ``"lethbridge_cda_2022"``."""
    return f"{season[0]}_{season[1]}"


def generated_weathers(
    n: int, seed: int = GENERATED_SEASONS_SEED, name: str = "generated_{k:03d}"
) -> dict[str, Any]:
    """``n`` seasons of the weather generator (seed ``seed``, default
    :data:`GENERATED_SEASONS_SEED`), as weather series dated in the paper's year, keyed by
    ``name.format(k=k)``."""
    import torch

    from scmarl.weather.generator import GENERATOR_SEASON_START, WeatherGenerator
    from scmarl.weather.series import GENERATED_STATION, WeatherSeries

    g = WeatherGenerator().sample(n, torch.Generator().manual_seed(seed))
    start = date(PAPER_SEASON[1], *GENERATOR_SEASON_START)
    return {
        name.format(k=k): WeatherSeries.from_arrays(
            start,
            g.tavg_c[k].numpy(),
            g.precip_mm[k].numpy(),
            g.et0_mm[k].numpy(),
            station=GENERATED_STATION,
            source=f"WeatherGenerator(seed={seed})[{k}]",
        )
        for k in range(n)
    }


def runs_field_csv(cfg: ReproduceConfig) -> str | None:
    """The field file the protocol's runs already in the runs folder were trained on (the
    first such run's copy, :func:`~scmarl.training.run_field.recorded_field_csv`; ``None``: none
    was, or there are no runs yet)."""
    from scmarl.training.run_field import recorded_field_csv

    if not cfg.runs_path.is_dir():
        return None
    for run in plan(cfg):
        found = recorded_field_csv(run.run_dir)
        if found is not None:
            return found
    return None


def _rewards(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    from scmarl.training.trainer import METRICS_FILE

    out: dict[str, list[tuple[int, float]]] = {}
    for line in (Path(run_dir) / METRICS_FILE).read_text().splitlines():
        if not line.strip():
            continue
        row = json.loads(line)
        for key, value in row.items():
            parts = key.split("/")
            if len(parts) == 3 and parts[0] == "train" and parts[2] == "episode_reward":
                out.setdefault(parts[1], []).append((int(row["episodes"]), float(value)))
    return out


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return sum(vals) / len(vals) if vals else None


def _estimate(d: dict):
    from scmarl.reproduction.stats import Estimate

    return Estimate(d["mean"], d["low"], d["high"], d["n_training"], d["n_noise"])


def metric_estimates(rows, label: str, weather: str | None = None) -> dict[str, dict]:
    """Every :data:`TABLE_METRICS` metric of ``label``: nested bootstrap over training seeds."""
    out = {}
    for metric in TABLE_METRICS:
        g = grouped(rows, label, metric, weather)
        if g:
            out[metric] = nested_bootstrap(list(g.values())).to_dict()
    return out


def pooled_estimates(rows, label: str) -> dict[str, dict]:
    """Every metric of ``label`` over all its seasons: one value per season (its mean over
    training and noise seeds), bootstrapped over seasons."""
    out = {}
    weathers = sorted({r["weather"] for r in rows if r["label"] == label})
    for metric in TABLE_METRICS:
        per = []
        for w in weathers:
            vals = [v for vs in grouped(rows, label, metric, w).values() for v in vs]
            if vals:
                per.append(sum(vals) / len(vals))
        if per:
            out[metric] = nested_bootstrap(per).to_dict() | {"seasons": len(per)}
    return out


def pair_table(rows, proposed: str, baseline: str, labels: Sequence[str]) -> dict:
    """A paper table: each label's metrics, and the paired comparison proposed − baseline
    (difference, relative difference of the means, win share, verdict per metric)."""
    result: dict[str, Any] = {"schedulers": {n: metric_estimates(rows, n) for n in labels}}
    comp = {}
    for metric, direction in CLAIM_DIRECTIONS.items():
        a, b = grouped(rows, proposed, metric), grouped(rows, baseline, metric)
        common = sorted(set(a) & set(b))
        if not common:
            continue
        ta, tb = [a[s] for s in common], [b[s] for s in common]
        diff = paired_difference(ta, tb)
        ma, mb = nested_bootstrap(ta).mean, nested_bootstrap(tb).mean
        comp[metric] = {
            "difference": diff.to_dict(),
            "relative_difference_percent": 100.0 * (ma - mb) / mb if mb else None,
            "proposed_mean": ma,
            "baseline_mean": mb,
            "win_share": win_share(ta, tb, "lower" if direction == "negative" else "higher"),
            "claimed_direction": direction,
            "verdict": verdict(diff, direction),
            "training_seeds": common,
        }
    result["comparison"] = comp
    result["pair"] = [proposed, baseline]
    return result


def alignment_record(res) -> dict:
    """JSON-ready counts of one :class:`~scmarl.evaluation.alignment.AlignmentResult`, keyed by
    tolerance label (``u_min``, ``1 mm/day``), with the fraction the same states give when the
    *applied* amounts u = c·a are compared with c instead of the prescriptions a
    (``applied_reading_fraction``: every c = 0 state agrees by construction)."""
    import torch

    out = {}
    c = res.decision.reshape(-1).to(bool)
    a = res.raw_amounts_mm.to(dtype=torch.float64)
    for count in res.counts:
        key = "u_min" if count.label.startswith("u_min") else count.label
        tol = torch.as_tensor(count.tolerance_mm, dtype=torch.float64)
        # the reading on applied amounts u = c·a: a c = 0 state always agrees (u = 0)
        applied = (~c) | (a > tol).all(-1)
        out[key] = {
            "fraction": count.fraction,
            "successes": count.successes,
            "n": count.n,
            "c1": [count.successes_irrigate, count.n_irrigate],
            "c0": [count.successes_skip, count.n_skip],
            "applied_reading_fraction": float(applied.double().mean()),
        }
    return out


def alignment_summary(per_seed: dict) -> dict:
    """Mean, bootstrap interval over training seeds and worst seed of each tolerance."""
    out = {}
    keys = next(iter(per_seed.values())).keys()
    for k in keys:
        fr = {s: rec[k]["fraction"] for s, rec in per_seed.items()}
        est = nested_bootstrap(list(fr.values()))
        worst = min(fr, key=fr.get)
        out[k] = {
            "mean": est.mean,
            "ci95": est.ci95,
            "estimate": est.to_dict(),
            "worst_seed": worst,
            "worst": fr[worst],
            "applied_reading_mean": sum(
                rec[k].get("applied_reading_fraction", float("nan")) for rec in per_seed.values()
            )
            / len(per_seed),
            "c0_aligned": sum(rec[k]["c0"][0] for rec in per_seed.values()),
            "c0_states": sum(rec[k]["c0"][1] for rec in per_seed.values()),
        }
    return out


#: How a part's stored result is reused: when its inputs are the same (the season parts, the
#: curves, the tables), or never (it runs every time and is stored when its result changed).
KEEP_BY_INPUTS, KEEP_WHEN_CHANGED = "inputs", "changed"


@dataclass(frozen=True)
class Part:
    """One part of the reproduction, as :meth:`Reproduction.run_part` runs it.

    Attributes:
        name: its name (``--parts``, ``parts/{name}.json``).
        inputs: the :class:`Reproduction` method giving what it rests on (``None``: not ready).
        compute: the method computing its result from those inputs.
        keep: :data:`KEEP_BY_INPUTS` or :data:`KEEP_WHEN_CHANGED`.
    """

    name: str
    inputs: str
    compute: str
    keep: str = KEEP_BY_INPUTS


#: Every part, in the protocol's order (:data:`~scmarl.reproduction.protocol.PARTS`).
PARTS = {
    p.name: p
    for p in (
        Part("train", "training_inputs", "compute_train", KEEP_WHEN_CHANGED),
        Part("surrogate", "training_inputs", "compute_surrogate", KEEP_WHEN_CHANGED),
        Part("agents", "training_inputs", "compute_agents", KEEP_WHEN_CHANGED),
        Part("curves", "curves_inputs", "compute_curves"),
        Part("table2", "training_inputs", "compute_table2", KEEP_WHEN_CHANGED),
        Part("table1", "table1_inputs", "compute_table1"),
        Part("table3", "table3_inputs", "compute_table3"),
        Part("alignment", "alignment_inputs", "compute_alignment"),
        Part("table4", "table4_inputs", "compute_table4"),
        Part("heldout", "heldout_inputs", "compute_heldout"),
        Part("generated", "generated_inputs", "compute_generated"),
        Part("oracle", "oracle_inputs", "compute_oracle"),
        Part("beyond", "beyond_inputs", "compute_beyond"),
    )
}


def reproduce(config: ReproduceConfig, log_fn: Callable[[str], None] = print) -> dict:
    """Run the configured parts in order, then write ``results.json`` and ``REPORT.md``
    (after every part, so the folder always reports what is done).

    Returns:
        The content of ``results.json``.
    """
    from scmarl.reproduction.report import write_results

    rep = Reproduction(config)
    if rep.cfg.field_csv is not None:
        log_fn(f"[reproduce] field: {rep.cfg.field_csv} ({rep.field.n_zones} zones)")
    results = write_results(rep)
    for name in config.parts:
        t0 = time.perf_counter()
        log_fn(f"[reproduce] {name} ...")
        if rep.run_part(name) is None:
            log_fn(f"[reproduce] {name}: skipped (its inputs are not ready)")
        dt = time.perf_counter() - t0
        log_fn(f"[reproduce] {name}: {_minutes(dt)}")
        results = write_results(rep)
    return results


def _minutes(seconds: float) -> str:
    return f"{seconds:.1f} s" if seconds < 120 else f"{seconds / 60:.1f} min"


__all__ = [
    "ALIGNMENT_CLAIM_THRESHOLD",
    "PARTS",
    "Part",
    "Reproduction",
    "finished_runs",
    "pair_table",
    "reproduce",
    "season_key",
]
