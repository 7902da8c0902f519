"""Oracle-guided agents: behaviour cloning of the oracle's schedules on training windows,
optional DAgger relabelling, and a run folder PPO starts from (issue 25, item 5;
docs/training.md, "Oracle-guided agents"; settings
:class:`~scmarl.settings.imitation.ImitationConfig`).

1. **Teacher windows** (:func:`draw_windows`): ``windows`` training episodes of the run's
   length, each with :data:`~scmarl.settings.imitation.DEFAULT_TAIL_DAYS` more days, drawn by
   the training sampler from the weather generator or the *training-role* station seasons
   (:func:`check_teacher_seasons` refuses every other season, the held-out ones above all).
2. **Teacher** (:func:`solve_teacher`): the oracle's mixed-integer problem (Σ_i J_i + R_c·Σ_t c_t
   over one shared c per day and per-zone amounts in [c·u_min, c·u_max], the MPC's Richards model
   at 12 steps per day, :func:`~scmarl.control.season_search.search_season` with the triggered
   rule's schedule as an extra start) on the window's *true* weather from the env's *true*
   initial state, with the small budget of
   :data:`~scmarl.settings.imitation.DEFAULT_TEACHER_SEARCH`. A window whose no-irrigation cost is
   at most one event's least cost is provably idle and needs no search. Every solve is cached as
   one JSON file named by the SHA-256 of its content (field, heads, forcing, search settings;
   :class:`TeacherCache`, atomic writes), with its solve time: a second run reuses it, and its
   time still counts in the training cost.
3. **Demonstrations** (:func:`teach`): the env itself (the training env's settings, its
   observation scaling, noise and augmentation; a :class:`~scmarl.envs.FixedWeatherSource` of
   the windows, episodes starting on the window's first day) is rolled along the teacher's
   schedule; each day's observations of every group are stored with the teacher's c and
   amounts of that day (the labels).
4. **Behaviour cloning** (:func:`behaviour_cloning`): Adam on the negative log-likelihood of
   the teacher's actions under each group's policy: the coordinator's categorical on c, each
   zone's squashed Gaussian on its amount (labels kept
   :data:`~scmarl.settings.imitation.AMOUNT_LABEL_MARGIN`·u_max inside the bounds). SCMARL's
   zones read c from the augmentation, fed the teacher's c; on c = 0 days they learn to
   prescribe nothing (``idle_zone_target="zero"``: nothing is applied and their reward charges
   R_u per prescribed metre) or nothing at all (``"mask"``). Zones that do not see c (DMARL, the
   centralized agent's amounts) learn the c = 1 days only.
5. **DAgger** (:func:`dagger_round`, off by default): the BC policy is rolled
   deterministically in every window; ``dagger_states`` of the days it visits are relabelled
   with the teacher solved from the true state reached there over the rest of the window, added
   to the demonstrations, and BC continues on all of them.
6. **The run folder** (:func:`imitate`): ``config.json`` (the agents' ``TrainConfig``, the
   field and weather records and the ``imitation`` record: teacher solves, cache hits, solve
   time, BC and DAgger cost, metrics), ``checkpoints/last.pt`` (the BC agents, update 0: it
   loads like any run, e.g. ``RLScheduler.from_run``) and :data:`IMITATION_FILE` (per-window
   teacher results and the BC curve). ``scmarl train --init-from RUN`` (``TrainConfig.init_from``)
   starts PPO from its weights and records the BC run and its cost.

Metrics (:func:`imitation_metrics`, :func:`closed_loop_agreement`): the imitation loss per group,
the balanced accuracy of c (mean of the hit rates on event and idle days: a constant policy
scores 0.5 however rare the events), the amount error on event days, and in closed loop (the
policy driving the env in the teacher's windows) the agreement with the teacher's decisions and
the window cost of the applied schedule on the teacher's model relative to the teacher's.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from scmarl.algorithms import build_agents, get_algorithm
from scmarl.control.season_model import SeasonZoneModel
from scmarl.control.season_search import schedule_cost, search_season
from scmarl.envs.irrigation import IrrigationEnv
from scmarl.envs.weather_source import FixedWeatherSource
from scmarl.evaluation.oracle import simulate_scheduler
from scmarl.field import Field
from scmarl.io import atomic_write_text, json_safe, refuse_links
from scmarl.locks import FolderLock
from scmarl.modules.agents import Agents, HybridDistribution
from scmarl.physics.units import MM_PER_M
from scmarl.provenance import field_sha256
from scmarl.schedulers.rules import TriggeredScheduler
from scmarl.settings.imitation import (
    AMOUNT_LABEL_MARGIN,
    TEACHER_CACHE_DIR,
    ImitationConfig,
    parse_station_season,
)
from scmarl.settings.oracle import OracleConfig
from scmarl.training.checkpoint import save_checkpoint
from scmarl.training.config import IMITATION_KEY, TrainConfig
from scmarl.training.trainer import make_env
from scmarl.weather.sampler import SamplerConfig, TrainingWeatherSampler, WeatherBatch

#: Layout version of a teacher cache file (a change of layout or meaning bumps it, so old
#: files are never read as new ones: it is part of the key).
TEACHER_FORMAT = 1
#: The true forcing of a window the teacher solves on, in :class:`SeasonZoneModel` order.
FORCING_KEYS = ("rain_mm", "et0_mm", "kc", "rooting_depth_m", "canopy_fraction")
#: Name of the teacher's start on a provably idle window (no search ran).
IDLE_START = "provably_idle"
#: The BC run's file of per-window teacher results and the BC curve.
IMITATION_FILE = "imitation.json"
#: Default run folder name of a BC run.
RUN_NAME = "bc_{algo}_seed{seed}"
#: Key of the demonstrations' labels (a sub-tensordict: ``c``, ``amount_m``, ``window``,
#: ``day``, ``source``).
LABEL_KEY = "label"
#: Label ``source`` of the teacher's own rollouts and of DAgger's relabelled states.
FROM_TEACHER, FROM_DAGGER = 0, 1
#: Epochs between two rows of the BC curve.
BC_LOG_EVERY = 10
#: Seed offset of the minibatch generator of BC (the run's seed + this).
BC_SEED_OFFSET = 7


# ----------------------------------------------------------------------------- windows
def check_teacher_seasons(seasons) -> None:
    """Every (station, year) must be a training-role season.

    Raises:
        ValueError: naming the first season of another role (held out or the evaluation
            season) or no stored season.

    Examples:
        >>> check_teacher_seasons([("lethbridge_cda", 2018)])
        >>> check_teacher_seasons([("three_hills_agcm", 2012)])  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: three_hills_agcm 2012 is a held_out season: the teacher solves training-role...
    """
    from scmarl.weather.seasons import season_role

    for station, year in seasons:
        role = season_role(station, int(year))
        if role != "training":
            raise ValueError(
                f"{station} {year} is a {role} season: the teacher solves training-role seasons "
                "only (scmarl.weather.seasons.TRAINING_SEASONS), never the held-out or the "
                "evaluation ones"
            )


def window_days(config: TrainConfig, icfg: ImitationConfig) -> int:
    """Days of a teacher window: the episode, then the teacher's tail (at least the forecast
    days the agents see)."""
    k = int(config.env_kwargs.get("forecast_days", 0) or 0)
    return config.episode_days + max(icfg.tail_days, k)


def draw_windows(config: TrainConfig, icfg: ImitationConfig) -> tuple[WeatherBatch, dict]:
    """The teacher's windows ``[windows, window_days + 1]`` and where they come from.

    Drawn by :class:`~scmarl.weather.sampler.TrainingWeatherSampler` (``window_source``,
    ``et0_mode``, the training observation noise) with seed ``window_seed`` (default the run's
    seed); ``stations`` restricts the station seasons to those listed, each checked by
    :func:`check_teacher_seasons`.

    Raises:
        ValueError: a season that is not a training-role season.
        FileNotFoundError: station seasons without the weather data folder.
    """
    seasons = None
    keys = [parse_station_season(s) for s in icfg.stations]
    if keys:
        check_teacher_seasons(keys)
        from scmarl.weather.seasons import load_seasons

        seasons = load_seasons(keys)
    sampler = TrainingWeatherSampler(
        SamplerConfig(
            window_days=window_days(config, icfg),
            source=icfg.window_source,
            et0_mode=icfg.et0_mode,
        ),
        seasons=seasons,
    )
    if sampler.source != "generated":  # whatever the sampler loaded: training seasons only
        from scmarl.weather.seasons import TRAINING_SEASONS

        check_teacher_seasons(keys or TRAINING_SEASONS)
    seed = config.seed if icfg.window_seed is None else icfg.window_seed
    batch = sampler.sample(icfg.windows, torch.Generator().manual_seed(int(seed)))
    record = sampler.provenance() | {
        "teacher_windows": icfg.windows,
        "window_days": window_days(config, icfg),
        "et0_mode": icfg.et0_mode,
        "window_seed": int(seed),
    }
    return batch, record


def window_forcing(weather: WeatherBatch, row: int, start: int, stop: int) -> dict[str, Tensor]:
    """The true forcing of days ``start … stop − 1`` of window ``row`` (float64 ``[stop −
    start]`` each, :data:`FORCING_KEYS`)."""
    return {
        k: getattr(weather, k)[row, start:stop].detach().to(torch.float64).cpu()
        for k in FORCING_KEYS
    }


def teacher_env(config: TrainConfig, weather: WeatherBatch) -> TransformedEnv:
    """The training env of ``config`` (:func:`scmarl.training.make_env`'s settings, noise and
    observation scaling, seed ``config.seed``) on the fixed ``weather`` windows, one field per
    window, every episode starting on the window's first day."""
    return make_env(
        config,
        batch_size=int(weather.rain_mm.shape[0]),
        weather=FixedWeatherSource(weather),
        random_start=False,
    )


# ----------------------------------------------------------------------------- the teacher
@dataclass
class TeacherPlan:
    """The teacher's schedule of one window (or of the rest of a window from a state).

    Attributes:
        key: the content hash it is cached under (:func:`teacher_key`).
        decisions: c per day ``[H]`` (bool).
        amounts_mm: u ``[H, M]`` [mm] (0 on c = 0 days).
        cost: Σ_i J_i + R_c·(events) of the schedule on the teacher's model.
        idle_cost: the cost of never irrigating.
        start: the search start that won (``"provably_idle"``: no search was needed).
        moves_tried: local-search moves evaluated.
        solve_s: wall time of the solve [s] (of the original solve when read from the cache).
        cached: read from the cache (not solved by this call).
    """

    key: str
    decisions: np.ndarray
    amounts_mm: np.ndarray
    cost: float
    idle_cost: float
    start: str
    moves_tried: int
    solve_s: float
    cached: bool = False

    @property
    def n_events(self) -> int:
        return int(self.decisions.sum())

    def to_json(self) -> dict[str, Any]:
        return {
            "format": TEACHER_FORMAT,
            "key": self.key,
            "decisions": self.decisions.astype(int).tolist(),
            "amounts_mm": self.amounts_mm.tolist(),
            "cost": self.cost,
            "idle_cost": self.idle_cost,
            "start": self.start,
            "moves_tried": self.moves_tried,
            "solve_s": self.solve_s,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TeacherPlan:
        return cls(
            key=str(data["key"]),
            decisions=np.asarray(data["decisions"], dtype=bool),
            amounts_mm=np.asarray(data["amounts_mm"], dtype=np.float64),
            cost=float(data["cost"]),
            idle_cost=float(data["idle_cost"]),
            start=str(data["start"]),
            moves_tried=int(data["moves_tried"]),
            solve_s=float(data["solve_s"]),
            cached=True,
        )


def teacher_key(field: Field, heads: Tensor, forcing: dict[str, Tensor], ocfg: OracleConfig) -> str:
    """SHA-256 of a teacher problem: the field's content, the true heads, the forcing and the
    search settings (float64 bytes; :data:`TEACHER_FORMAT` included).

    Examples:
        >>> f = Field.lethbridge()
        >>> w = {k: torch.ones(3) for k in FORCING_KEYS}
        >>> a = teacher_key(f, f.initial_heads(), w, OracleConfig())
        >>> a == teacher_key(f, f.initial_heads(), w, OracleConfig()), len(a)
        (True, 64)
        >>> a == teacher_key(f, f.initial_heads(), w, OracleConfig(max_moves=3))
        False
    """
    h = hashlib.sha256()
    head = {
        "format": TEACHER_FORMAT,
        "field": field_sha256(field),
        "search": json_safe(dataclasses.asdict(ocfg)),
    }
    h.update(json.dumps(head, sort_keys=True).encode())
    for name, value in (("heads", heads), *((k, forcing[k]) for k in FORCING_KEYS)):
        arr = np.ascontiguousarray(torch.as_tensor(value).detach().cpu().to(torch.float64).numpy())
        h.update(f"{name}{arr.shape}".encode())
        h.update(arr.tobytes())
    return h.hexdigest()


class TeacherCache:
    """Solved teacher problems on disk: one JSON file per problem, named by its
    :func:`teacher_key` (written atomically, so an interrupted run leaves whole files only and
    resumes where it stopped).

    Attributes:
        folder: the cache folder.
        hits: problems read from the cache by this object.
        solved: problems solved (and written) by this object.
    """

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.hits = self.solved = 0

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def get(self, key: str) -> TeacherPlan | None:
        """The cached plan of ``key`` (``None``: none, or a file that does not read as one)."""
        path = self.path(key)
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text())
            if data.get("format") != TEACHER_FORMAT or data.get("key") != key:
                return None
            plan = TeacherPlan.from_json(data)
        except (OSError, ValueError, KeyError, TypeError):
            return None  # damaged: solved again and overwritten
        self.hits += 1
        return plan

    def put(self, plan: TeacherPlan) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.path(plan.key), json.dumps(plan.to_json()))
        self.solved += 1


def solve_teacher(
    field: Field,
    heads: Tensor,
    forcing: dict[str, Tensor],
    ocfg: OracleConfig,
    cache: TeacherCache | None = None,
) -> TeacherPlan:
    """The teacher's schedule from true ``heads`` ``[M, N]`` over the true ``forcing``
    (:func:`window_forcing`), read from ``cache`` when it holds it (see the module docstring).
    """
    key = teacher_key(field, heads, forcing, ocfg)
    if cache is not None:
        hit = cache.get(key)
        if hit is not None:
            return hit
    t0 = time.perf_counter()
    h0 = torch.as_tensor(heads).detach().cpu().to(torch.float64)
    model = SeasonZoneModel(
        field, h0, *(forcing[k] for k in FORCING_KEYS), steps_per_day=ocfg.steps_per_day
    )
    horizon, m = model.horizon, model.n_zones
    idle_c = np.zeros(horizon, dtype=bool)
    idle_u = np.zeros((horizon, m))
    idle_cost = schedule_cost(
        model, idle_c, idle_u, mpc_config=ocfg.mpc, event_cost=ocfg.event_cost
    )
    u_min, _ = field.irrigation_bounds_mm(torch.float64)
    cheapest_event = ocfg.event_cost + ocfg.mpc.r_u / MM_PER_M * float(u_min.sum())
    if idle_cost <= cheapest_event:  # exact: every term of the cost is >= 0
        c, u, cost, start, moves = idle_c, idle_u, idle_cost, IDLE_START, 0
    else:
        c_tr, u_tr, _ = simulate_scheduler(model, TriggeredScheduler(surplus="u_min"))
        triggered = (c_tr, torch.as_tensor(u_tr.T.copy()))
        found = search_season(model, ocfg, extra_starts={"triggered": triggered})
        c = found.decisions.copy()
        u = found.amounts_mt.T.detach().cpu().numpy().copy()
        cost, start, moves = float(found.cost), found.start_name, found.moves_tried
    plan = TeacherPlan(
        key=key,
        decisions=np.asarray(c, dtype=bool),
        amounts_mm=np.asarray(u, dtype=np.float64),
        cost=float(cost),
        idle_cost=float(idle_cost),
        start=str(start),
        moves_tried=int(moves),
        solve_s=time.perf_counter() - t0,
    )
    if cache is not None:
        cache.put(plan)
    return plan


# ----------------------------------------------------------------------------- demonstrations
def _set_actions(base: IrrigationEnv, td: TensorDictBase, c: Tensor, amounts_m: Tensor) -> None:
    """Write the decision ``c`` ``[B]`` and the zone amounts ``[B, M]`` [m/day] into ``td``."""
    cg = base.coordinator_group
    td.set((cg, "action"), c.to(torch.int64).reshape(-1, 1).to(base.device))
    base.set_zone_actions(td, amounts_m)


def _observations(base: IrrigationEnv, td: TensorDictBase) -> TensorDictBase:
    """The groups' observations of ``td`` (and the state), cloned."""
    keys = [(g, "observation") for g in (base.coordinator_group, *base.zone_groups)]
    return td.select(*keys, *(("state", k) for k in base.state_entry_keys)).clone()


def _labels(c: Tensor, amounts_m: Tensor, window: Tensor, day: Tensor, source: int) -> TensorDict:
    n = c.shape[0]
    return TensorDict(
        {
            "c": c.to(torch.int64),
            "amount_m": amounts_m.to(torch.float32),
            "window": window.to(torch.int64),
            "day": day.to(torch.int64),
            "source": torch.full((n,), source, dtype=torch.int64),
        },
        batch_size=[n],
    )


def teach(
    config: TrainConfig,
    weather: WeatherBatch,
    ocfg: OracleConfig,
    cache: TeacherCache | None = None,
    *,
    tail_days: int,
    progress: bool = False,
) -> tuple[list[TeacherPlan], TensorDict]:
    """Solve the teacher in every window from the env's true initial state, then roll the env
    along the teacher's schedules (see the module docstring).

    Returns:
        (one :class:`TeacherPlan` per window, the demonstrations ``[windows × episode_days]``:
        every group's ``observation``, the ``state`` and the labels under :data:`LABEL_KEY`,
        window-major).
    """
    env = teacher_env(config, weather)
    base: IrrigationEnv = env.base_env
    field, t = base.field, config.episode_days
    horizon = t + int(tail_days)
    td = env.reset()
    heads = td.get(("state", "heads"))
    plans = []
    for b in range(heads.shape[0]):
        plans.append(
            solve_teacher(field, heads[b], window_forcing(weather, b, 0, horizon), ocfg, cache)
        )
        if progress:
            p = plans[-1]
            print(
                f"[teacher] window {b + 1}/{heads.shape[0]}: {p.n_events} events, "
                f"cost {p.cost:.0f}, {'cached' if p.cached else f'{p.solve_s:.1f} s'}",
                flush=True,
            )
    c = torch.as_tensor(np.stack([p.decisions[:t] for p in plans]))  # [B, T]
    u = torch.as_tensor(np.stack([p.amounts_mm[:t] for p in plans])) / MM_PER_M  # [B, T, M]
    days = []
    with torch.no_grad():
        for k in range(t):
            _set_actions(base, td, c[:, k], u[:, k])
            days.append(_observations(base, td))
            td = step_mdp(env.step(td))
    env.close(raise_if_closed=False)
    b = heads.shape[0]
    obs = torch.stack(days, dim=1).reshape(b * t)  # window-major
    window = torch.arange(b).repeat_interleave(t)
    day = torch.arange(t).repeat(b)
    obs.set(LABEL_KEY, _labels(c.reshape(-1), u.reshape(b * t, -1), window, day, FROM_TEACHER))
    return plans, obs


# ----------------------------------------------------------------------------- behaviour cloning
def zone_u_max_m(config: TrainConfig) -> Tensor:
    """The zones' u_max ``[M]`` [m/day] of the run's field (float32, the actions' dtype)."""
    _, u_max_mm = config.make_field().irrigation_bounds_mm(torch.float64)
    return (u_max_mm / MM_PER_M).to(torch.float32)


def _amount_target(amounts_m: Tensor, u_max_m: Tensor, margin: float) -> Tensor:
    """Amount labels kept ``margin``·u_max inside [0, u_max] (``[n, M]``)."""
    hi = u_max_m.to(amounts_m)
    return torch.minimum(torch.maximum(amounts_m, margin * hi), (1.0 - margin) * hi)


def _policy_inputs(agents: Agents, batch: TensorDictBase) -> TensorDictBase:
    """``batch`` with the teacher's c as the coordinator's action, augmented for the zones
    that see it (SCMARL)."""
    cg = agents.coordinator_group
    groups = {}
    for g in (cg, *agents.zone_groups):
        sub = batch.get(g)
        groups[g] = TensorDict({"observation": sub.get("observation")}, sub.batch_size)
    td = TensorDict(groups, batch.batch_size)
    td.set((cg, "action"), batch.get((LABEL_KEY, "c")).reshape(-1, 1))
    if agents.augmentation is not None:
        agents.augmentation(td)
    return td


def group_nll(
    agents: Agents,
    batch: TensorDictBase,
    u_max_m: Tensor,
    *,
    idle_zone_target: str = "zero",
    margin: float = AMOUNT_LABEL_MARGIN,
) -> dict[str, Tensor]:
    """The negative log-likelihood of the teacher's actions under each learning group's
    policy (means over the labelled days and zones; see the module docstring).

    Args:
        agents: the agents.
        batch: demonstrations ``[n]`` (:func:`teach`).
        u_max_m: the zones' u_max ``[M]`` [m/day].
        idle_zone_target: ``"zero"`` or ``"mask"`` (zones that see c, on c = 0 days).
        margin: labels are kept this fraction of u_max inside the bounds.

    Returns:
        Group → loss (a scalar tensor with gradients).
    """
    td = _policy_inputs(agents, batch)
    c = batch.get((LABEL_KEY, "c"))
    on = (c == 1).to(torch.float32)
    target = _amount_target(batch.get((LABEL_KEY, "amount_m")), u_max_m, margin)
    sees_c = agents.augmentation is not None
    idle_zero = sees_c and idle_zone_target == "zero"
    if idle_zero:
        zero = margin * u_max_m.to(target)
        target = torch.where(on.bool()[:, None], target, zero.expand_as(target))
    out: dict[str, Tensor] = {}
    for g in agents.groups:
        dist = agents.actors[g].get_dist(td)
        if isinstance(dist, HybridDistribution):  # the centralized agent: c and M amounts
            lp_c = dist.decision.log_prob(c.reshape(-1, 1)).reshape(-1)
            lp_a = dist.amounts.log_prob(target.unsqueeze(1)).reshape(-1)
            out[g] = -lp_c.mean() - _masked_mean(lp_a, on)
        elif agents.data_groups[g] == agents.coordinator_group:
            out[g] = -dist.log_prob(c.reshape(-1, 1)).mean()
        else:
            zones = agents.layout.zone_slice(agents.data_groups[g])
            lp = dist.log_prob(target[:, zones].unsqueeze(-1))  # [n, k]
            lp = lp.reshape(lp.shape[0], -1).mean(-1)
            out[g] = -_masked_mean(lp, on)
            if idle_zero:  # its own mean: the rare event days weigh as much as the idle ones
                out[g] = out[g] - _masked_mean(lp, 1.0 - on)
    return out


def _masked_mean(x: Tensor, weight: Tensor) -> Tensor:
    """Σ weight·x / Σ weight (0 without weight)."""
    return (x * weight).sum() / weight.sum().clamp(min=1.0)


def _predict(agents: Agents, batch: TensorDictBase) -> tuple[Tensor, Tensor]:
    """The policy's deterministic c ``[n]`` and amounts ``[n, M]`` [m/day] on the
    demonstrations, the zones given the teacher's c."""
    td = _policy_inputs(agents, batch)
    cg = agents.coordinator_group
    parts: dict[str, Tensor] = {}
    with torch.no_grad():
        for g in agents.groups:
            dist = agents.actors[g].get_dist(td)
            if isinstance(dist, HybridDistribution):
                joint = dist.deterministic_sample.reshape(td.batch_size[0], -1)
                return joint[:, 0].round().long(), joint[:, 1:]
            if agents.data_groups[g] == cg:
                c = dist.probs.argmax(-1).reshape(-1)
            else:
                a = dist.deterministic_sample
                parts[agents.data_groups[g]] = a.reshape(a.shape[0], -1)
    return c, agents.layout.gather(parts)


def balanced_accuracy(predicted, teacher) -> float:
    """Mean of the hit rates on the teacher's event days and on its idle days (a class that
    does not occur is left out; ``nan`` when neither does).

    Examples:
        >>> balanced_accuracy([0, 0, 0, 0], [0, 0, 0, 1]), balanced_accuracy([0, 1], [0, 1])
        (0.5, 1.0)
    """
    p = np.asarray(predicted).astype(bool).reshape(-1)
    t = np.asarray(teacher).astype(bool).reshape(-1)
    rates = [float((p[t == v] == v).mean()) for v in (True, False) if (t == v).any()]
    return float(np.mean(rates)) if rates else float("nan")


def imitation_metrics(
    agents: Agents, demos: TensorDictBase, u_max_m: Tensor, *, idle_zone_target: str = "zero"
) -> dict[str, float]:
    """The imitation loss (per group and summed) and the open-loop agreement on ``demos``:
    c accuracy and balanced accuracy, the amount error on the teacher's event days [mm]."""
    with torch.no_grad():
        losses = group_nll(agents, demos, u_max_m, idle_zone_target=idle_zone_target)
    c_pred, a_pred = _predict(agents, demos)
    c = demos.get((LABEL_KEY, "c"))
    on = c == 1
    a = demos.get((LABEL_KEY, "amount_m"))
    out = {f"loss/{g}": float(v) for g, v in losses.items()}
    out["loss"] = float(sum(losses.values()))
    out["c_accuracy"] = float((c_pred == c).float().mean())
    out["c_balanced_accuracy"] = balanced_accuracy(c_pred.numpy(), c.numpy())
    out["teacher_event_fraction"] = float(on.float().mean())
    out["policy_event_fraction"] = float((c_pred == 1).float().mean())
    err = (a_pred[on] - a[on]).abs() * MM_PER_M
    out["amount_mae_mm"] = float(err.mean()) if bool(on.any()) else float("nan")
    return out


def behaviour_cloning(
    agents: Agents,
    demos: TensorDictBase,
    u_max_m: Tensor,
    icfg: ImitationConfig,
    *,
    generator: torch.Generator,
    epochs: int | None = None,
    progress: bool = False,
) -> list[dict[str, float]]:
    """Adam (``bc_lr``) on the summed :func:`group_nll` of every actor, ``epochs`` (default
    ``bc_epochs``) passes over shuffled minibatches of ``bc_batch_size`` days; the critics are
    not touched.

    Returns:
        The BC curve: one row every :data:`BC_LOG_EVERY` epochs (and the last), with the epoch,
        the mean minibatch loss and the full-data loss per group.
    """
    params = [p for g in agents.groups for p in agents.actors[g].parameters()]
    opt = torch.optim.Adam(params, lr=icfg.bc_lr)
    n = int(demos.batch_size[0])
    epochs = icfg.bc_epochs if epochs is None else int(epochs)
    curve = []
    for epoch in range(1, epochs + 1):
        perm = torch.randperm(n, generator=generator)
        total, steps = 0.0, 0
        for i in range(0, n, icfg.bc_batch_size):
            mb = demos[perm[i : i + icfg.bc_batch_size]]
            loss = sum(
                group_nll(agents, mb, u_max_m, idle_zone_target=icfg.idle_zone_target).values()
            )
            opt.zero_grad()
            loss.backward()
            opt.step()
            total, steps = total + float(loss.detach()), steps + 1
        if epoch % BC_LOG_EVERY == 0 or epoch == epochs:
            with torch.no_grad():
                full = group_nll(agents, demos, u_max_m, idle_zone_target=icfg.idle_zone_target)
            row = {"epoch": epoch, "minibatch_loss": total / max(steps, 1)}
            row.update({f"loss/{g}": float(v) for g, v in full.items()})
            row["loss"] = float(sum(full.values()))
            curve.append(row)
            if progress and epoch % (10 * BC_LOG_EVERY) == 0:
                print(f"[bc] epoch {epoch}/{epochs}: loss {row['loss']:.4f}", flush=True)
    return curve


# ----------------------------------------------------------------------------- closed loop
def policy_rollout(config: TrainConfig, weather: WeatherBatch, agents: Agents) -> TensorDictBase:
    """The deterministic policy of ``agents`` driving :func:`teacher_env` through one episode
    per window (``[windows, episode_days]``, the env's seed: the teacher's initial states)."""
    env = teacher_env(config, weather)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(config.episode_days, agents.policy, break_when_any_done=False)
    env.close(raise_if_closed=False)
    return td


def closed_loop_agreement(
    config: TrainConfig,
    weather: WeatherBatch,
    plans: list[TeacherPlan],
    agents: Agents,
    ocfg: OracleConfig,
) -> dict[str, float]:
    """The policy in closed loop in the teacher's windows against the teacher's schedules.

    Returns:
        ``c_agreement`` (days with the teacher's c), ``c_balanced_accuracy``, ``events`` and
        ``teacher_events`` (per window), ``amount_mae_mm`` (days both irrigate) and
        ``cost_ratio``: the mean over windows of the applied schedule's cost over the episode on
        the teacher's model (from the same true initial state, no noise) divided by the
        teacher's schedule's cost over the same days.
    """
    td = policy_rollout(config, weather, agents)
    base_env = teacher_env(config, weather)
    base: IrrigationEnv = base_env.base_env
    heads = base_env.reset().get(("state", "heads"))
    base_env.close(raise_if_closed=False)
    t = config.episode_days
    c_pol = td.get((base.coordinator_group, "action")).reshape(len(plans), t).bool().numpy()
    applied = td.get(("next", "diagnostics", "irrigation_mm")).numpy()  # [B, T, M]
    c_t = np.stack([p.decisions[:t] for p in plans])
    u_t = np.stack([p.amounts_mm[:t] for p in plans])
    both = c_pol & c_t
    ratios = []
    for b in range(len(plans)):
        forcing = window_forcing(weather, b, 0, t)
        model = SeasonZoneModel(
            base.field,
            heads[b].to(torch.float64),
            *(forcing[k] for k in FORCING_KEYS),
            steps_per_day=ocfg.steps_per_day,
        )
        kw = {"mpc_config": ocfg.mpc, "event_cost": ocfg.event_cost}
        mine = schedule_cost(model, c_pol[b], applied[b], **kw)
        theirs = schedule_cost(model, c_t[b], u_t[b], **kw)
        ratios.append(mine / theirs if theirs > 0 else float("nan"))
    err = np.abs(applied[both] - u_t[both])
    return {
        "c_agreement": float((c_pol == c_t).mean()),
        "c_balanced_accuracy": balanced_accuracy(c_pol, c_t),
        "events": float(c_pol.sum(1).mean()),
        "teacher_events": float(c_t.sum(1).mean()),
        "amount_mae_mm": float(err.mean()) if err.size else float("nan"),
        "cost_ratio": float(np.nanmean(ratios)) if np.isfinite(ratios).any() else float("nan"),
    }


# ----------------------------------------------------------------------------- DAgger
def dagger_round(
    config: TrainConfig,
    weather: WeatherBatch,
    agents: Agents,
    ocfg: OracleConfig,
    cache: TeacherCache | None,
    *,
    tail_days: int,
    states: int,
    generator: torch.Generator,
) -> tuple[TensorDict, dict[str, float]]:
    """One DAgger round: roll the policy, relabel ``states`` visited days per window with the
    teacher solved from the true state reached there over the rest of the window.

    Returns:
        (the relabelled demonstrations, ``{"solves", "solved_now", "solve_s", "solve_s_now",
        "relabelled", "disagreements"}``: disagreements are days where the teacher's c differs
        from the policy's).
    """
    td = policy_rollout(config, weather, agents)
    field = config.make_field()
    cg = agents.coordinator_group
    b_n, t = td.batch_size
    horizon = t + int(tail_days)
    rows, labels, stats = [], [], {"solves": 0, "solved_now": 0, "solve_s": 0.0, "solve_s_now": 0.0}
    disagree = 0
    groups = (cg, *agents.zone_groups)
    for b in range(b_n):
        days = torch.randperm(t, generator=generator)[: min(states, t)].sort().values.tolist()
        for d in days:
            step = td[b, d]
            plan = solve_teacher(
                field,
                step.get(("state", "heads")),
                window_forcing(weather, b, d, horizon),
                ocfg,
                cache,
            )
            stats["solves"] += 1
            stats["solve_s"] += plan.solve_s
            if not plan.cached:
                stats["solved_now"] += 1
                stats["solve_s_now"] += plan.solve_s
            c = int(plan.decisions[0])
            disagree += int(c != int(step.get((cg, "action")).reshape(-1)[0]))
            rows.append(step.select(*[(g, "observation") for g in groups], "state").clone())
            labels.append((c, torch.as_tensor(plan.amounts_mm[0]) / MM_PER_M, b, d))
    obs = torch.stack(rows)
    n = len(labels)
    obs.set(
        LABEL_KEY,
        _labels(
            torch.tensor([x[0] for x in labels]),
            torch.stack([x[1] for x in labels]),
            torch.tensor([x[2] for x in labels]),
            torch.tensor([x[3] for x in labels]),
            FROM_DAGGER,
        ),
    )
    stats.update(relabelled=n, disagreements=disagree)
    return obs, stats


# ----------------------------------------------------------------------------- the run
@dataclass
class ImitationResult:
    """What :func:`imitate` returns.

    Attributes:
        run_dir: the BC run folder (``scmarl train --init-from`` it).
        record: the ``imitation`` record of its ``config.json``.
        plans: the teacher's plan of every window.
        demos: the demonstrations BC was trained on (DAgger's included).
        agents: the BC agents.
    """

    run_dir: Path
    record: dict[str, Any]
    plans: list[TeacherPlan]
    demos: TensorDict
    agents: Agents = dataclasses.field(repr=False)


def run_folder(config: TrainConfig) -> Path:
    """The folder :func:`imitate` writes: ``out_dir/run_name`` (default :data:`RUN_NAME`)."""
    name = config.run_name or RUN_NAME.format(algo=config.algo, seed=config.seed)
    return Path(config.out_dir) / name


def imitate(
    config: TrainConfig, icfg: ImitationConfig | None = None, *, progress: bool | None = None
) -> ImitationResult:
    """Build the BC run of ``config``'s agents (see the module docstring).

    Args:
        config: the agents' settings (algorithm, networks, env, field, seed, output folder).
        icfg: the teacher's and BC's settings.
        progress: print one line per teacher window and BC stage (default ``config.progress``).

    Raises:
        ValueError: a composite algorithm (``"decentralized"``), several seeds, a season that
            is not a training-role season, a link in the run folder.
    """
    icfg = icfg or ImitationConfig()
    progress = config.progress if progress is None else progress
    if get_algorithm(config.algo).composite:
        raise ValueError(f"algo {config.algo!r} trains other runs: imitate one of its algorithms")
    if config.seeds:
        raise ValueError("imitate builds one run: give seed, not seeds")
    if config.init_from is not None:
        raise ValueError("imitate starts its agents afresh; init_from is for the PPO run after it")
    check_teacher_seasons([parse_station_season(s) for s in icfg.stations])  # before any file
    run_dir = run_folder(config)
    refuse_links(run_dir, "run folder")
    with FolderLock(run_dir, "run folder"):
        return _imitate(config, icfg, run_dir, progress)


def _imitate(
    config: TrainConfig, icfg: ImitationConfig, run_dir: Path, progress: bool
) -> ImitationResult:
    from scmarl.training.trainer import (
        CHECKPOINT_FILE,
        CONFIG_FILE,
        make_env,
        run_records,
    )

    t_all = time.perf_counter()
    if config.num_threads is not None:
        torch.set_num_threads(config.num_threads)
    ocfg = icfg.teacher_search()
    cache = TeacherCache(icfg.cache_dir or Path(config.out_dir) / TEACHER_CACHE_DIR)
    weather, weather_record = draw_windows(config, icfg)

    t0 = time.perf_counter()
    plans, demos = teach(config, weather, ocfg, cache, tail_days=icfg.tail_days, progress=progress)
    teach_s = time.perf_counter() - t0

    torch.manual_seed(config.seed)  # the agents PPO would start from (trainer: same order)
    env = make_env(config, batch_size=1)
    agents = build_agents(config, env)
    env.close(raise_if_closed=False)
    u_max_m = zone_u_max_m(config)
    idle = icfg.idle_zone_target
    before = imitation_metrics(agents, demos, u_max_m, idle_zone_target=idle)
    loop_before = closed_loop_agreement(config, weather, plans, agents, ocfg)

    gen = torch.Generator().manual_seed(config.seed + BC_SEED_OFFSET)
    t0 = time.perf_counter()
    curve = behaviour_cloning(agents, demos, u_max_m, icfg, generator=gen, progress=progress)
    bc_s = time.perf_counter() - t0
    after_bc = imitation_metrics(agents, demos, u_max_m, idle_zone_target=idle)
    loop_bc = closed_loop_agreement(config, weather, plans, agents, ocfg)

    rounds = []
    for r in range(icfg.dagger_rounds):
        t0 = time.perf_counter()
        new, stats = dagger_round(
            config,
            weather,
            agents,
            ocfg,
            cache,
            tail_days=icfg.tail_days,
            states=icfg.dagger_states,
            generator=gen,
        )
        label_s = time.perf_counter() - t0
        demos = torch.cat([demos, new])
        t1 = time.perf_counter()
        more = behaviour_cloning(agents, demos, u_max_m, icfg, generator=gen, progress=progress)
        stats.update(
            round=r + 1,
            demonstrations=int(demos.batch_size[0]),
            label_s=label_s,
            bc_s=time.perf_counter() - t1,
            final_loss=more[-1]["loss"],
            closed_loop=closed_loop_agreement(config, weather, plans, agents, ocfg),
        )
        bc_s += stats["bc_s"]
        rounds.append(stats)
        curve += [{**row, "dagger_round": r + 1} for row in more]
        if progress:
            print(
                f"[dagger] round {r + 1}: {stats['relabelled']} states relabelled, "
                f"{stats['disagreements']} disagreements, closed-loop balanced accuracy "
                f"{stats['closed_loop']['c_balanced_accuracy']:.3f}",
                flush=True,
            )
    after = imitation_metrics(agents, demos, u_max_m, idle_zone_target=idle)
    loop_after = loop_bc if not rounds else rounds[-1]["closed_loop"]

    teacher_s = sum(p.solve_s for p in plans)
    dagger_s = sum(r["solve_s"] for r in rounds)
    record = {
        "settings": json_safe(dataclasses.asdict(icfg)),
        "teacher": {
            "search": json_safe(dataclasses.asdict(ocfg)),
            "windows": len(plans),
            "horizon_days": config.episode_days + icfg.tail_days,
            "label_days": config.episode_days,
            "solved_now": sum(not p.cached for p in plans),
            "cache_hits": sum(p.cached for p in plans),
            "solve_s": teacher_s,
            "solve_s_now": sum(p.solve_s for p in plans if not p.cached),
            "events_per_window": float(np.mean([p.n_events for p in plans])),
            "cache_dir": str(cache.folder),
        },
        "dagger": rounds,
        "bc": {"epochs": icfg.bc_epochs, "demonstrations": int(demos.batch_size[0])},
        "metrics": {
            "untrained": before,
            "bc": after_bc,
            "final": after,
            "closed_loop_untrained": loop_before,
            "closed_loop_bc": loop_bc,
            "closed_loop_final": loop_after,
        },
        "cost": {
            "teacher_solve_s": teacher_s,
            "dagger_solve_s": dagger_s,
            "oracle_solve_s": teacher_s + dagger_s,
            "teach_wall_s": teach_s,
            "bc_s": bc_s,
            "wall_s": time.perf_counter() - t_all,
        },
    }
    run_dir.mkdir(parents=True, exist_ok=True)
    recorded = dataclasses.asdict(config)
    records = run_records(config, run_dir, weather_record)
    recorded.update(records)
    recorded[IMITATION_KEY] = record
    atomic_write_text(run_dir / CONFIG_FILE, json.dumps(json_safe(recorded), indent=2))
    save_checkpoint(
        run_dir / CHECKPOINT_FILE,
        update=0,
        config=recorded,
        agents=agents.state_dict(),
        optimisers={},
        rng={},
        history=[{"update": 0, **{f"bc/{k}": v for k, v in after.items()}}],
    )
    details = {
        "windows": [
            {
                "key": p.key,
                "events": p.n_events,
                "cost": p.cost,
                "idle_cost": p.idle_cost,
                "start": p.start,
                "moves_tried": p.moves_tried,
                "solve_s": p.solve_s,
                "cached": p.cached,
                "decisions": p.decisions.astype(int).tolist(),
            }
            for p in plans
        ],
        "bc_curve": curve,
    }
    atomic_write_text(run_dir / IMITATION_FILE, json.dumps(json_safe(details), indent=1))
    if progress:
        m = record["metrics"]
        print(
            f"[bc] balanced accuracy of c (closed loop): "
            f"{m['closed_loop_untrained']['c_balanced_accuracy']:.3f} untrained → "
            f"{m['closed_loop_final']['c_balanced_accuracy']:.3f}; oracle solve time "
            f"{record['cost']['oracle_solve_s']:.1f} s",
            flush=True,
        )
    return ImitationResult(run_dir, record, plans, demos, agents)


__all__ = [
    "FORCING_KEYS",
    "IMITATION_FILE",
    "ImitationResult",
    "TeacherCache",
    "TeacherPlan",
    "balanced_accuracy",
    "behaviour_cloning",
    "check_teacher_seasons",
    "closed_loop_agreement",
    "dagger_round",
    "draw_windows",
    "group_nll",
    "imitate",
    "imitation_metrics",
    "run_folder",
    "solve_teacher",
    "teach",
    "teacher_env",
    "teacher_key",
    "window_forcing",
    "zone_u_max_m",
]
