"""The reproduction's ``beyond`` part: schedulers that try to close the gap to the oracle.

The paper's conclusion names three ways forward (forecasts, the EKF's belief as the state, and
root-zone summaries for the coordinator); this part trains all three and the oracle-guided
agents (:mod:`scmarl.training.imitation`) as methods (:data:`~scmarl.reproduction.protocol.
BEYOND_METHODS`), each on ``beyond_seeds`` training seeds, and runs them with paper SCMARL (the
protocol's own runs), the triggered rule and, when asked for, the forecast MPC on the held-out
station seasons and on generated seasons. Every schedule is scored on the oracle's objective
and noise-free model (:func:`~scmarl.control.season_search.schedule_cost`) against the oracle
solved on the same season, so each scheduler gets its *oracle gap*: the relative extra cost
``(cost − oracle) / oracle`` and the gaps in water, events, band violation and yield, with
95 % intervals over seasons, and its paired difference to paper SCMARL season by season.

Resumable like every part: the methods' runs live under ``OUT/beyond_runs/{tag}/seed_{s}``
(:class:`BeyondRuns`; kept agents copied there count as finished), the seasons are stored one
per file under ``OUT/seasons/beyond/``, the generated seasons' oracles under
``OUT/seasons/oracle/``, and each row keeps its schedule's cost, so a folder restored without
season files resumes without running its old seasons again. docs/reproduction.md is the guide.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Sub-folder of the methods' training runs in the reproduction folder, and of their agents
#: alone (the ``agents`` part: small enough to keep with the results).
BEYOND_RUNS_DIR, BEYOND_AGENTS_DIR = "beyond_runs", "beyond_agents"
#: The paper's scheduler every method is paired with (its protocol runs).
BASELINE = "scmarl"
#: The rule every method is also compared with.
RULE = "triggered"
#: Where a row's schedule cost is kept (the season files may be gone).
COST_KEY = "schedule_cost"
#: Largest relative extra cost of the issue's target for the best learned scheduler.
TARGET_RELATIVE_COST = 0.5
#: Largest yield loss against paper SCMARL of the same target [kg/m²].
TARGET_YIELD_LOSS = 0.002
#: Most events of the same target, as a multiple of the oracle's.
TARGET_EVENTS_RATIO = 2.0


def method_tag(label: str) -> str:
    """A method's folder name: ``"scmarl[bc+ppo]"`` → ``"scmarl_bc_ppo"``.

    Examples:
        >>> method_tag("scmarl[forecast3]"), method_tag("scmarl[bc+ppo]")
        ('scmarl_forecast3', 'scmarl_bc_ppo')
    """
    return re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9]", "_", label)).strip("_")


@dataclass
class BeyondRuns:
    """The training runs of the beyond methods in one reproduction folder.

    A PPO method's runs are a sweep plan (``plan`` of the protocol with the method's
    ``TrainConfig`` fields); a BC method's run is :func:`~scmarl.training.imitation.imitate`'s
    folder ``{tag}/seed_{s}``; a BC + PPO method's PPO run starts from its BC method's run of
    the same seed (``init_from``).

    Args:
        rep: the :class:`~scmarl.reproduction.pipeline.Reproduction`.
    """

    rep: Any
    _finished: dict[str, dict[int, Path]] = field(default_factory=dict, init=False, repr=False)

    @property
    def root(self) -> Path:
        return self.rep.out / BEYOND_RUNS_DIR

    def seeds(self) -> list[int]:
        return list(range(int(self.rep.cfg.beyond_seeds)))

    def teacher_cache(self) -> Path:
        """The teacher solves of every BC run (shared: the same window is solved once)."""
        return self.root / "teacher_cache"

    def bc_dir(self, label: str, seed: int) -> Path:
        return self.root / method_tag(label) / f"seed_{seed}"

    def ppo_plan(self, label: str, seed: int):
        """The sweep run of ``label``'s PPO training on ``seed`` (``None``: the method has no
        PPO run of its own, or its BC start is not there yet)."""
        from scmarl.reproduction.protocol import BEYOND_METHODS, plan

        m = BEYOND_METHODS[label]
        if m.algo is None or not m.ppo:
            return None
        base = dict(m.train)
        if m.imitation is not None:
            start = self.bc_dir(m.bc_label(label), seed)
            if not _has_bc_record(start):
                return None
            base["init_from"] = str(start)
        (run,) = plan(self.rep.cfg, [m.algo], [seed], out=self.root / method_tag(label), base=base)
        return run

    def finished(self, label: str) -> dict[int, Path]:
        """``{seed: run folder}`` of ``label``'s finished runs (cached until :meth:`train`)."""
        if label not in self._finished:
            self._finished[label] = self._find_finished(label)
        return self._finished[label]

    def _find_finished(self, label: str) -> dict[int, Path]:
        from scmarl.reproduction.protocol import BEYOND_METHODS
        from scmarl.training.sweep.runs import inspect_run

        m = BEYOND_METHODS[label]
        out = {}
        for s in self.seeds():
            if m.imitation is not None and not m.ppo:
                if self._bc_finished(label, s):
                    out[s] = self.bc_dir(label, s)
                continue
            run = self.ppo_plan(label, s)
            if run is not None and inspect_run(run)[0]:
                out[s] = run.run_dir
        return out

    def train(self, labels: Sequence[str]) -> None:
        """Build every missing run of ``labels``: the BC runs first (one process, the teacher
        cached), then the PPO runs in one sweep (``workers`` at a time)."""
        from scmarl.reproduction.protocol import BEYOND_METHODS
        from scmarl.training.sweep.ray import run_sweep

        bc = {BEYOND_METHODS[lb].bc_label(lb) for lb in labels if BEYOND_METHODS[lb].imitation}
        for label in sorted(bc):
            for s in self.seeds():
                if not self._bc_finished(label, s):
                    self._imitate(label, s)
        todo = []
        for label in labels:
            for s in self.seeds():
                run = self.ppo_plan(label, s)
                if run is not None:
                    todo.append(run)
        if todo:
            cfg = self.rep.cfg
            run_sweep(
                todo, self.root, workers=cfg.workers, address=cfg.address, progress=cfg.progress
            )
        self._finished.clear()

    def bc_configs(self, label: str, seed: int):
        """The ``(TrainConfig, ImitationConfig)`` of ``label``'s BC run on ``seed``."""
        from scmarl.reproduction.protocol import BEYOND_METHODS, PROTOCOL_PROFILE
        from scmarl.settings.imitation import ImitationConfig
        from scmarl.training import TrainConfig

        m = BEYOND_METHODS[label]
        cfg = self.rep.cfg
        field_file = {"field_csv": cfg.field_csv} if cfg.field_csv is not None else {}
        config = TrainConfig.from_profile(
            PROTOCOL_PROFILE,
            **(dict(cfg.train_overrides) | field_file | dict(m.train)),
            algo=m.algo,
            seed=seed,
            out_dir=str(self.root / method_tag(label)),
            run_name=f"seed_{seed}",
            logger="none",
            progress=False,
        )
        icfg = ImitationConfig(**({"cache_dir": str(self.teacher_cache())} | dict(m.imitation)))
        return config, icfg

    def _bc_finished(self, label: str, seed: int) -> bool:
        """Whether ``label``'s BC run on ``seed`` is there.

        Raises:
            ValueError: the folder holds a BC run with other settings (agents, env or BC).
        """
        import dataclasses

        from scmarl.training.config import IMITATION_KEY, resume_differences
        from scmarl.training.trainer import CONFIG_FILE

        run = self.bc_dir(label, seed)
        if not _has_bc_record(run):
            return False
        config, icfg = self.bc_configs(label, seed)
        saved = json.loads((run / CONFIG_FILE).read_text())
        diffs = resume_differences(saved, config)
        mine = dataclasses.asdict(icfg)
        theirs = saved.get(IMITATION_KEY, {}).get("settings", {})
        unused = {"cache_dir"}  # where solves are cached; DAgger's states without DAgger
        if mine["dagger_rounds"] == 0 == theirs.get("dagger_rounds"):
            unused.add("dagger_states")
        diffs += [
            f"{k}: {theirs.get(k)!r} → {v!r}"
            for k, v in mine.items()
            if k not in unused and json.loads(json.dumps(v)) != theirs.get(k)
        ]
        if diffs:
            raise ValueError(
                f"{run} holds a BC run with other settings ({'; '.join(diffs)}); use another "
                "--out or remove that folder"
            )
        return True

    def _imitate(self, label: str, seed: int) -> None:
        from scmarl.training.imitation import imitate

        config, icfg = self.bc_configs(label, seed)
        imitate(config, icfg, progress=self.rep.cfg.progress)

    def training_minutes(self, label: str) -> dict[str, Any]:
        """Mean training time of ``label``'s finished runs [min], the teacher's oracle solves
        included for the oracle-guided methods (a BC + PPO run counts its BC run too); runs
        without a timing record (kept agents) are not counted."""
        from scmarl.reproduction.protocol import BEYOND_METHODS
        from scmarl.training.sweep.runs import trained_wall_s
        from scmarl.training.sweep.summary import t_interval

        m = BEYOND_METHODS[label]
        walls = []
        for s, run in self.finished(label).items():
            total = 0.0
            if m.imitation is not None:
                bc = _bc_cost(self.bc_dir(m.bc_label(label), s))
                if bc is None:
                    continue
                total += bc
            if m.ppo:
                ppo = trained_wall_s(run)
                if ppo is None:
                    continue
                total += ppo
            walls.append(total / 60.0)
        if not walls:
            return {"runs_timed": 0}
        mean, half = t_interval(walls)
        return {"minutes_per_run": mean, "ci95_half_width": half, "runs_timed": len(walls)}


def _has_bc_record(run: Path) -> bool:
    from scmarl.training.imitation import IMITATION_FILE

    return (Path(run) / IMITATION_FILE).is_file()


def _bc_cost(run: Path) -> float | None:
    """A BC run's cost [s]: its wall time with every teacher solve at the time it took when it
    was solved (a cached solve costs this run nothing, but it is counted as if it were not)."""
    from scmarl.training.config import IMITATION_KEY
    from scmarl.training.trainer import CONFIG_FILE

    try:
        rec = json.loads((Path(run) / CONFIG_FILE).read_text())[IMITATION_KEY]
        cost, now = rec["cost"], rec["teacher"]["solve_s_now"] + rec["cost"]["dagger_solve_s"]
        return float(cost["oracle_solve_s"]) + float(cost["wall_s"]) - float(now)
    except (OSError, ValueError, KeyError, TypeError):
        return None


# ----------------------------------------------------------------------------- scoring
def add_costs(rows: list[dict], jobs: Sequence, store: Path, model) -> list[dict]:
    """Give every row its applied schedule's cost on the oracle's objective (``COST_KEY``),
    from its stored season file; a kept row has it already."""
    from scmarl.control.season_search import schedule_cost
    from scmarl.evaluation.compare import load_stored_season

    for row, job in zip(rows, jobs, strict=True):
        if row.get(COST_KEY) is None:
            res = load_stored_season(store / job.file_name())
            row[COST_KEY] = float(schedule_cost(model, res.decision, res.irrigation_mm))
            row["season_wall_s"], row["season_days"] = float(res.wall_s), len(res.dates)
    return rows


#: The gaps of the beyond table: gap key → the metric whose difference it is (scheduler −
#: oracle).
BEYOND_GAPS = {
    "gap_irrigation_mm": "irrigation_mean_depth_mm",
    "gap_irrigation_events": "irrigation_events",
    "gap_band_violation": "band_violation_integral_total",
    "gap_yield_kg_m2": "yield_field_kg_m2",
}


def per_season(rows: Sequence[Mapping], oracles: Mapping[str, Mapping]) -> dict[str, dict]:
    """label → season → the means over its rows of that season (training and noise seeds):
    the relative extra cost, each of :data:`BEYOND_GAPS`, events and the oracle's events.

    Examples:
        >>> rows = [{"label": "a", "weather": "w", "schedule_cost": 3.0, "irrigation_events": 4}]
        >>> orc = {"w": {"summary": {"cost": 2.0, "n_events": 2}, "metrics": {}}}
        >>> per_season(rows, orc)["a"]["w"]["relative_extra_cost"]
        0.5
    """
    acc: dict[str, dict[str, list[Mapping]]] = {}
    for r in rows:
        if r["weather"] in oracles and r.get(COST_KEY) is not None:
            acc.setdefault(r["label"], {}).setdefault(r["weather"], []).append(r)
    out: dict[str, dict] = {}
    for label, seasons in acc.items():
        for key, rs in seasons.items():
            o = oracles[key]
            ref = float(o["summary"]["cost"])
            # a season the oracle spends nothing on has no relative cost (as the oracle part)
            rel = [(r[COST_KEY] - ref) / ref for r in rs] if ref > 0 else []
            d = {
                "relative_extra_cost": _mean(rel),
                "extra_cost": _mean([r[COST_KEY] - ref for r in rs]),
            }
            for gap, metric in BEYOND_GAPS.items():
                mine, theirs = _mean([r.get(metric) for r in rs]), o["metrics"].get(metric)
                d[gap] = None if mine is None or theirs is None else mine - theirs
            d["events"] = _mean([r.get("irrigation_events") for r in rs])
            d["oracle_events"] = float(o["summary"]["n_events"])
            d["yield_kg_m2"] = _mean([r.get("yield_field_kg_m2") for r in rs])
            d["rows"] = len(rs)
            out.setdefault(label, {})[key] = d
    return out


def summarise(seasons: Mapping[str, Mapping[str, Mapping]]) -> dict[str, dict]:
    """Each label's mean over seasons with a 95 % bootstrap interval over seasons, and its
    paired difference to :data:`BASELINE` (relative extra cost and yield, on the seasons both
    have)."""
    from scmarl.reproduction.stats import nested_bootstrap

    def est(values):
        vals = [v for v in values if v is not None]
        return nested_bootstrap(vals).to_dict() | {"seasons": len(vals)} if vals else None

    base = seasons.get(BASELINE, {})
    out = {}
    for label, per in seasons.items():
        keys = sorted(per)
        s: dict[str, Any] = {
            k: est([per[w][k] for w in keys])
            for k in ("relative_extra_cost", *BEYOND_GAPS, "events")
        }
        events = sum(per[w]["events"] or 0.0 for w in keys)
        oracle_events = sum(per[w]["oracle_events"] for w in keys)
        s["events_ratio"] = events / oracle_events if oracle_events else None
        both = [w for w in keys if w in base]
        if label != BASELINE and both:
            rel = [
                per[w]["relative_extra_cost"] - base[w]["relative_extra_cost"]
                for w in both
                if per[w]["relative_extra_cost"] is not None
            ]
            dy = [per[w]["yield_kg_m2"] - base[w]["yield_kg_m2"] for w in both]
            s["minus_scmarl"] = {"relative_extra_cost": est(rel), "yield_kg_m2": est(dy)}
        out[label] = s
    return out


def target_check(summary: Mapping[str, Mapping], learned: Sequence[str]) -> dict[str, Any]:
    """The issue's target for the best learned scheduler (lowest mean relative extra cost among
    ``learned``): cost ≤ :data:`TARGET_RELATIVE_COST`, yield ≥ SCMARL's − :data:`TARGET_YIELD_LOSS`,
    events ≤ :data:`TARGET_EVENTS_RATIO` × the oracle's; each part met or not."""
    have = [lb for lb in learned if (summary.get(lb) or {}).get("relative_extra_cost")]
    if not have:
        return {}
    best = min(have, key=lambda lb: summary[lb]["relative_extra_cost"]["mean"])
    s = summary[best]
    dy = (s.get("minus_scmarl") or {}).get("yield_kg_m2")
    return {
        "best_learned": best,
        "relative_extra_cost": s["relative_extra_cost"]["mean"],
        "cost_met": s["relative_extra_cost"]["mean"] <= TARGET_RELATIVE_COST,
        "yield_minus_scmarl": None if dy is None else dy["mean"],
        "yield_met": None if dy is None else dy["mean"] >= -TARGET_YIELD_LOSS,
        "events_ratio": s["events_ratio"],
        "events_met": s["events_ratio"] is not None and s["events_ratio"] <= TARGET_EVENTS_RATIO,
    }


#: Days of the unbatched season each label's decision time is measured on.
TIMING_DAYS = 30


def decision_times(
    rep, labels_runs: Mapping[str, tuple[str, Path | None]], season, rows: Sequence[Mapping]
) -> dict:
    """Seconds per day of the closed loop of each label, and the decision's share of it.

    A scheduler that runs seasons in a batch is timed on one unbatched season of
    :data:`TIMING_DAYS` days of ``season`` (``(station, year)``); one that cannot be batched
    (the MPCs) already ran its seasons alone, so its stored seasons' wall times in ``rows`` are
    used. The decision's share is that minus the triggered rule's seconds per day (its decision
    is a comparison, so its season is the loop's own cost: solver and EKF), at least 0 (two
    timings of the same loop differ by a few per cent).
    """
    from dataclasses import replace

    from scmarl.evaluation.season import SeasonRunner, load_evaluation_weather
    from scmarl.reproduction.seasons import SeasonJob, build_job_scheduler

    days = TIMING_DAYS if rep.cfg.season_days is None else min(TIMING_DAYS, rep.cfg.season_days)
    runner = SeasonRunner(
        field=rep.field,
        weather=load_evaluation_weather(*season),
        config=replace(rep.season_config(), n_days=days),
    )
    ctx, cache, out = rep.context(), {}, {}
    for label, (name, run) in {RULE: (RULE, None), **labels_runs}.items():
        sched = build_job_scheduler(SeasonJob(label, name, run, None, 0, "t"), ctx, cache)
        if not hasattr(sched, "spawn"):
            walls = [
                r["season_wall_s"] / r["season_days"]
                for r in rows
                if r["label"] == label and r.get("season_wall_s") and r.get("season_days")
            ]
            if walls:
                out[label] = {"season_s_per_day": sum(walls) / len(walls), "seasons": len(walls)}
            continue
        t0 = time.perf_counter()
        res = runner.run(sched, seed=0, progress=False)
        out[label] = {"season_s_per_day": (time.perf_counter() - t0) / len(res.dates)}
    floor = out[RULE]["season_s_per_day"]
    for d in out.values():
        d["decision_s_per_day"] = max(d["season_s_per_day"] - floor, 0.0)
    return out


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [float(v) for v in values if v is not None]
    return sum(vals) / len(vals) if vals else None


__all__ = [
    "BASELINE",
    "BEYOND_GAPS",
    "BEYOND_AGENTS_DIR",
    "BEYOND_RUNS_DIR",
    "BeyondRuns",
    "add_costs",
    "decision_times",
    "method_tag",
    "per_season",
    "summarise",
    "target_check",
]
