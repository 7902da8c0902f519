"""The figures of a training run: the reward curves (``reward_curves.png`` of one run, the
mean ± std figure over seeds, paper Fig. 6)."""

from __future__ import annotations

from pathlib import Path

from scmarl.io import atomic_save_figure


def plot_reward_curves(histories: list[list[dict]], path: Path, title: str) -> Path:
    """One panel per agent: episode reward vs episodes (mean ± std over ``histories``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    keys = [k for k in histories[0][0] if k.endswith("/episode_reward")]
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3.0), squeeze=False)
    n = min(len(h) for h in histories)
    for ax, key in zip(axes[0], keys, strict=True):
        x = np.array([row["episodes"] for row in histories[0][:n]])
        y = np.array([[row[key] for row in h[:n]] for h in histories])
        mean, std = y.mean(0), y.std(0)
        ax.plot(x, mean, lw=1.2)
        if len(histories) > 1:
            ax.fill_between(x, mean - std, mean + std, alpha=0.3)
        ax.set_title(key.split("/")[1], fontsize=9)
        ax.set_xlabel("episode")
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    axes[0][0].set_ylabel("mean episode reward")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return atomic_save_figure(fig, path, dpi=110)
