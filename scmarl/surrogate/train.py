"""Training and evaluation of the per-zone LSTM surrogate (``scmarl surrogate train``).

Data: the training-role seasons (Lethbridge CDA 2015–2021, Lethbridge Demo Farm 2009–2021);
those of :attr:`SurrogateConfig.validation_years` (2021) are the validation set, used to keep the
best epoch. Held out: Lethbridge CDA 2023–2024 and Demo Farm 2022–2024
(:data:`SURROGATE_HELD_OUT_SEASONS`) with their own seeded random irrigation. Without the
weather data folder every set is drawn from the weather generator with its own seed.

Loss: mean squared error of θ_RZ in units of the per-zone increment scale; the first
``one_step_epochs`` epochs use one-step windows, later epochs ``unroll_days`` days unrolled open
loop through :meth:`FieldSurrogate.rollout` (the MPC's use).

Metrics per zone (:func:`evaluate_surrogate`): one-step RMSE over every day, and the
``horizon``-day open-loop RMSE over every start day (windows completely inside the season; past
days before the season start padded by :func:`~scmarl.surrogate.model.pad_past`'s rule), and
the same for persistence (θ stays at its start value).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import Tensor

from scmarl.field import Field
from scmarl.io import atomic_save_figure
from scmarl.settings.surrogate import DEFAULT_OUT_DIR, HELD_OUT_SEED_OFFSET, SurrogateConfig
from scmarl.surrogate.data import (
    SurrogateData,
    generate_surrogate_data,
    generated_seasons,
    season_split,
    station_seasons,
)
from scmarl.surrogate.model import FieldSurrogate
from scmarl.weather.seasons import find_weather_dir, training_seasons

#: Held-out seasons of the surrogate metrics (the Lethbridge held-out seasons).
SURROGATE_HELD_OUT_SEASONS = (
    ("lethbridge_cda", 2023),
    ("lethbridge_cda", 2024),
    ("lethbridge_demo_farm_imcin", 2022),
    ("lethbridge_demo_farm_imcin", 2023),
    ("lethbridge_demo_farm_imcin", 2024),
)
#: Samples per chunk of the (gradient-free) evaluation.
EVAL_CHUNK = 2048
#: Seed offset of the generated validation seasons (no data folder).
VALIDATION_SEED_OFFSET = 1
#: Names of the output files.
MODEL_FILE, METRICS_FILE, FIGURE_FILE = "model.pt", "metrics.json", "surrogate_heldout.png"


@dataclass
class SurrogateTrainResult:
    """What :func:`train_surrogate` returns.

    Attributes:
        model: the trained (best-validation) model, in eval mode.
        metrics: the content of ``metrics.json``.
        out_dir: the output folder.
        model_path: ``model.pt``.
        metrics_path: ``metrics.json``.
        figure_path: the PNG of predicted vs simulated θ_RZ (``None`` if matplotlib failed).
    """

    model: FieldSurrogate
    metrics: dict
    out_dir: Path
    model_path: Path
    metrics_path: Path
    figure_path: Path | None = None
    history: list = field(default_factory=list)


def sample_windows(
    data: SurrogateData, rows: Tensor, starts: Tensor, days: int, lookback: int
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Rollout inputs and targets of samples (trajectory ``rows[i]``, first day ``starts[i]``).

    Returns:
        ``(past [M, B, L−1, 5], theta0 [M, B], future [M, B, days, 4], target [M, B, days])``;
        past days before the season start repeat day 0 (the :func:`pad_past` rule).

    Examples:
        >>> from scmarl.surrogate.data import generated_seasons
        >>> d = generate_surrogate_data(generated_seasons(1, 0), trajectories=1,
        ...                             steps_per_day=4, end=(5, 20), progress=False)
        >>> p, t0, fu, y = sample_windows(d, torch.tensor([0]), torch.tensor([0]), 3, 5)
        >>> p.shape, fu.shape, bool((p[:, :, :, 0] == t0[..., None]).all())
        (torch.Size([3, 1, 4, 5]), torch.Size([3, 1, 3, 4]), True)
    """
    feats = data.features()  # [M, N, T, 5]
    t_n = feats.shape[2]
    if bool((starts < 0).any()) or bool((starts + days > t_n).any()):
        raise ValueError(f"start days must lie in [0, {t_n - days}] for {days} days")
    back = torch.arange(-(lookback - 1), 0)
    past_idx = (starts[:, None] + back).clamp(min=0)  # [B, L-1]
    fut_idx = starts[:, None] + torch.arange(days)  # [B, days]
    r = rows[:, None]
    past = feats[:, r, past_idx]  # [M, B, L-1, 5]
    future = feats[:, r, fut_idx][..., 1:]
    theta0 = data.theta[:, rows, starts]
    target = data.theta[:, r, fut_idx + 1]
    return past, theta0, future, target


def scaling_from_data(data: SurrogateData) -> tuple[Tensor, Tensor, Tensor]:
    """(min ``[M, 5]``, max ``[M, 5]``, increment std ``[M]``) of the training data."""
    feats = data.features().flatten(1, 2)
    delta = (data.theta[..., 1:] - data.theta[..., :-1]).flatten(1)
    return feats.amin(1), feats.amax(1), delta.std(1)


@torch.no_grad()
def evaluate_surrogate(
    model: FieldSurrogate, data: SurrogateData, horizon: int = 14, stride: int = 1
) -> dict:
    """Per-zone RMSE of the model and of persistence on ``data``.

    Returns:
        ``{zone: {"one_step_rmse", "open_loop_rmse", "persistence_one_step_rmse",
        "persistence_open_loop_rmse"}}`` (θ in m³/m³); the open loop covers start days
        ``0, stride, …`` with ``start + horizon ≤ T``.
    """
    model.eval()
    n_rows, t_n = data.theta.shape[1], data.n_days
    if horizon > t_n:
        raise ValueError(f"horizon {horizon} exceeds the {t_n} simulated days")
    lb = model.lookback
    dt = model.x_lo.dtype
    out = {}
    for key, h, st in (("one_step", 1, 1), ("open_loop", horizon, stride)):
        starts = torch.arange(0, t_n - h + 1, st)
        rows = torch.arange(n_rows).repeat_interleave(len(starts))
        starts = starts.repeat(n_rows)
        se = torch.zeros(model.n_zones, dtype=torch.float64)
        se_p = torch.zeros_like(se)
        count = 0
        for i in range(0, len(rows), EVAL_CHUNK):
            p, t0, fu, y = sample_windows(
                data, rows[i : i + EVAL_CHUNK], starts[i : i + EVAL_CHUNK], h, lb
            )
            pred = model.rollout(p.to(dt), t0.to(dt), fu.to(dt)).double()
            se += ((pred - y) ** 2).sum((1, 2))
            se_p += ((t0[..., None] - y) ** 2).sum((1, 2))
            count += y.shape[1] * y.shape[2]
        out[key] = (se / count).sqrt().tolist()
        out[f"persistence_{key}"] = (se_p / count).sqrt().tolist()
    return {
        z: {
            "one_step_rmse": out["one_step"][j],
            "open_loop_rmse": out["open_loop"][j],
            "persistence_one_step_rmse": out["persistence_one_step"][j],
            "persistence_open_loop_rmse": out["persistence_open_loop"][j],
        }
        for j, z in enumerate(model.zone_names)
    }


def _load_sets(config: SurrogateConfig, f: Field):
    """(training-role data, train indices, validation indices, held-out data, description)."""
    kw = dict(
        field=f,
        steps_per_day=config.steps_per_day,
        start=config.data_start,
        end=config.data_end,
        progress=config.progress,
    )
    source = config.weather
    if source == "auto":
        source = "stations" if find_weather_dir(required=False) is not None else "generated"
    if source == "stations":
        pairs = list(training_seasons())
        train_p, val_p = season_split(pairs, config.validation_years)
        ordered = train_p + val_p
        seasons = station_seasons(ordered)
        names = [f"{s} {y}" for s, y in ordered]
        ho_pairs = list(SURROGATE_HELD_OUT_SEASONS)
        ho_seasons = station_seasons(ho_pairs)
        ho_names = [f"{s} {y}" for s, y in ho_pairs]
        desc = "weather data folder (station seasons)"
    else:
        n_tr, n_val, n_ho = config.generated_seasons
        seasons = generated_seasons(n_tr, config.seed) + generated_seasons(
            n_val, config.seed + VALIDATION_SEED_OFFSET
        )
        names = [f"generated train {i}" for i in range(n_tr)]
        names += [f"generated validation {i}" for i in range(n_val)]
        ho_seasons = generated_seasons(n_ho, config.seed + HELD_OUT_SEED_OFFSET)
        ho_names = [f"generated held-out {i}" for i in range(n_ho)]
        train_p, val_p = [None] * n_tr, [None] * n_val
        desc = (
            "no weather data folder: WeatherGenerator seasons (training seed "
            f"{config.seed}, validation seed {config.seed + VALIDATION_SEED_OFFSET}, held-out "
            f"seed {config.seed + HELD_OUT_SEED_OFFSET})"
        )
    data = generate_surrogate_data(
        seasons, trajectories=config.trajectories, seed=config.seed, season_names=names, **kw
    )
    held = generate_surrogate_data(
        ho_seasons,
        trajectories=config.eval_trajectories,
        seed=config.seed + HELD_OUT_SEED_OFFSET,
        season_names=ho_names,
        **kw,
    )
    n_tr = len(train_p)
    tr_idx = list(range(n_tr))
    val_idx = list(range(n_tr, n_tr + len(val_p)))
    return data, tr_idx, val_idx, held, desc, names, ho_names


def fit_surrogate(
    model: FieldSurrogate,
    train: SurrogateData,
    validation: SurrogateData | None = None,
    config: SurrogateConfig | None = None,
) -> list[dict]:
    """Train ``model`` in place (scaling from ``train``); keeps the best-validation epoch.

    Returns:
        One dict per epoch (loss, validation one-step and open-loop RMSE averaged over zones).
    """
    cfg = config or model.config
    gen = torch.Generator().manual_seed(int(cfg.seed))
    model.set_scaling(*scaling_from_data(train))
    dt = model.x_lo.dtype
    dscale = model.delta_scale[:, None, None]
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    n_rows, t_n = train.theta.shape[1], train.n_days
    plan = []
    for e in range(cfg.epochs):
        k = 1 if e < cfg.one_step_epochs else min(cfg.unroll_days, t_n)
        plan.append((k, n_rows * (t_n - k + 1)))
    total = sum(math.ceil(n / cfg.batch_size) for _, n in plan)
    step = 0
    history, best, best_state, best_i = [], math.inf, None, 0
    bar = None
    if cfg.progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, desc="surrogate training", leave=False)
    for e, (k, n) in enumerate(plan):
        model.train()
        per_row = t_n - k + 1
        order = torch.randperm(n, generator=gen)
        loss_sum, batches = 0.0, 0
        for i in range(0, n, cfg.batch_size):
            idx = order[i : i + cfg.batch_size]
            p, t0, fu, y = sample_windows(train, idx // per_row, idx % per_row, k, model.lookback)
            lr = cfg.lr * (
                cfg.lr_final_fraction
                + (1 - cfg.lr_final_fraction) * 0.5 * (1 + math.cos(math.pi * step / total))
            )
            for g in opt.param_groups:
                g["lr"] = lr
            pred = model.rollout(p.to(dt), t0.to(dt), fu.to(dt))
            loss = (((pred - y.to(dt)) / dscale) ** 2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            loss_sum += float(loss.detach())
            batches += 1
            step += 1
            if bar is not None:
                bar.update(1)
                bar.set_postfix(epoch=e + 1, days=k, loss=f"{loss_sum / batches:.4f}")
        rec = {"epoch": e + 1, "unroll_days": k, "loss": loss_sum / max(batches, 1)}
        if validation is not None:
            m = evaluate_surrogate(model, validation, cfg.horizon, cfg.validation_stride)
            rec["val_one_step_rmse"] = sum(v["one_step_rmse"] for v in m.values()) / len(m)
            rec["val_open_loop_rmse"] = sum(v["open_loop_rmse"] for v in m.values()) / len(m)
            score = rec["val_open_loop_rmse"]
        else:
            score = -e
        if score < best:
            best, best_i = score, e
            best_state = {kk: v.detach().clone() for kk, v in model.state_dict().items()}
        history.append(rec)
    if bar is not None:
        bar.close()
    if best_state is not None:
        model.load_state_dict(best_state)
        history[best_i]["selected"] = True
    model.eval()
    return history


def format_metrics_table(zone_metrics: dict, title: str = "held-out θ_RZ RMSE [m³/m³]") -> str:
    """A fixed-width table of :func:`evaluate_surrogate` output.

    Examples:
        >>> print(format_metrics_table({"MZ1": {"one_step_rmse": 0.001, "open_loop_rmse": 0.004,
        ...     "persistence_one_step_rmse": 0.01, "persistence_open_loop_rmse": 0.05}}))
        held-out θ_RZ RMSE [m³/m³]
        zone    one-step  open-loop | persistence one-step  open-loop
        MZ1       0.0010     0.0040 |               0.0100     0.0500
    """
    lines = [title, "zone    one-step  open-loop | persistence one-step  open-loop"]
    for z, v in zone_metrics.items():
        lines.append(
            f"{z:<8}{v['one_step_rmse']:8.4f}{v['open_loop_rmse']:11.4f} | "
            f"{v['persistence_one_step_rmse']:20.4f}{v['persistence_open_loop_rmse']:11.4f}"
        )
    return "\n".join(lines)


@torch.no_grad()
def plot_heldout(model: FieldSurrogate, data: SurrogateData, path: Path, horizon: int) -> Path:
    """PNG of one held-out trajectory per zone: simulated θ_RZ, the one-step prediction and
    ``horizon``-day open-loop rollouts restarted from the truth every ``horizon`` days."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dt = model.x_lo.dtype
    t_n = data.n_days
    row = torch.tensor([0])
    fig, axes = plt.subplots(model.n_zones, 1, figsize=(10, 2.6 * model.n_zones), sharex=True)
    axes = [axes] if model.n_zones == 1 else list(axes)
    one_p, one_t0, one_f, _ = sample_windows(
        data, row.repeat(t_n), torch.arange(t_n), 1, model.lookback
    )
    one = model.rollout(one_p.to(dt), one_t0.to(dt), one_f.to(dt))[..., 0].double()
    starts = torch.arange(0, t_n - horizon + 1, horizon)
    p, t0, fu, _ = sample_windows(data, row.repeat(len(starts)), starts, horizon, model.lookback)
    ol = model.rollout(p.to(dt), t0.to(dt), fu.to(dt)).double()
    days = torch.arange(1, t_n + 1)
    for j, ax in enumerate(axes):
        ax.plot(torch.arange(t_n + 1), data.theta[j, 0], "k-", lw=1.5, label="Richards solver")
        ax.plot(days, one[j], "C0-", lw=0.8, label="surrogate, one step")
        for i, s in enumerate(starts.tolist()):
            ax.plot(
                torch.arange(s + 1, s + horizon + 1),
                ol[j, i],
                "C3-",
                lw=1.0,
                label=f"surrogate, {horizon}-day open loop" if i == 0 else None,
            )
        irr = data.irrigation_mm[j, 0]
        on = irr > 0
        ax.plot(days[on], torch.full((int(on.sum()),), float(data.theta[j, 0].min()) - 0.005), "b|")
        ax.set_ylabel(f"{model.zone_names[j]} θ_RZ")
    axes[0].set_title(f"held-out season {data.season_names[int(data.season[0])]} (| irrigation)")
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel(f"day since {data.dates[0].isoformat()}")
    fig.tight_layout()
    return atomic_save_figure(fig, path, dpi=110)


def train_surrogate(
    config: SurrogateConfig | None = None,
    field: Field | None = None,
    out_dir: str | Path = DEFAULT_OUT_DIR,
) -> SurrogateTrainResult:
    """Generate data, train, evaluate on held-out seasons and write ``model.pt``,
    ``metrics.json`` and the figure to ``out_dir``.

    Args:
        config: settings (default :class:`SurrogateConfig`).
        field: the field (default :meth:`Field.lethbridge`).
        out_dir: output folder (created).

    Returns:
        :class:`SurrogateTrainResult`.
    """
    cfg = config or SurrogateConfig()
    f = field or Field.lethbridge()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(int(cfg.seed))
    t0 = time.perf_counter()
    data, tr_idx, val_idx, held, desc, names, ho_names = _load_sets(cfg, f)
    t_data = time.perf_counter() - t0
    train_set, val_set = data.select(tr_idx), data.select(val_idx)
    model = FieldSurrogate(f.zone_names, cfg, torch.Generator().manual_seed(int(cfg.seed)))
    model.to(device=cfg.device)
    t1 = time.perf_counter()
    history = fit_surrogate(model, train_set, val_set, cfg)
    t_train = time.perf_counter() - t1
    t2 = time.perf_counter()
    held_m = evaluate_surrogate(model, held, cfg.horizon)
    t_eval = time.perf_counter() - t2
    metrics = {
        "weather": desc,
        "horizon_days": cfg.horizon,
        "held_out": held_m,
        "selected_epoch": next((h for h in history if h.get("selected")), {}),
        "history": history,
        "timings_s": {"data": t_data, "training": t_train, "evaluation": t_eval},
        "samples": {
            "train_trajectories": int(train_set.theta.shape[1]),
            "validation_trajectories": int(val_set.theta.shape[1]),
            "held_out_trajectories": int(held.theta.shape[1]),
            "days": data.n_days,
        },
        "config": cfg.to_dict(),
    }
    model.seasons = {
        "training": [names[i] for i in tr_idx],
        "validation": [names[i] for i in val_idx],
        "held_out": list(ho_names),
    }
    metrics["seasons"] = model.seasons
    model.metrics = {"held_out": held_m, "weather": desc}
    model_path = model.save(out / MODEL_FILE)
    fig_path = None
    try:
        fig_path = plot_heldout(model, held, out / FIGURE_FILE, cfg.horizon)
    except Exception as e:  # noqa: BLE001 - a figure failure must not lose the trained model
        metrics["figure_error"] = repr(e)
    metrics_path = out / METRICS_FILE
    metrics_path.write_text(json.dumps(metrics, indent=2))
    return SurrogateTrainResult(model, metrics, out, model_path, metrics_path, fig_path, history)
