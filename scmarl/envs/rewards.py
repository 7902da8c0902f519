"""The rewards of every agent and their weights, in one place (paper §4.2.3, §4.3, §5.2).

* :func:`band_reward`: r^z_i = −Q_lo|θ_RZ − ν_lo| below the band, −Q_hi|θ_RZ − ν_hi| above it,
  0 inside (θ_RZ of the successor state).
* :func:`zone_reward`: a local agent's r_la,i = α_la r^z_i + β_la(−R_u a_i), with the
  *prescribed* amount a_i [m/day] (a zone pays for what it asks, even on a c = 0 day).
* :func:`coordinator_reward`: r_ca = α_ca Σ_i r^z_i + β_ca(−R_c c).
* :func:`centralized_reward`: the centralized hybrid agent's Σ_i r_la,i − β_ca R_c c, from the
  zone rewards the env wrote (what the trainer uses).
* :func:`single_agent_reward`: the same sum written from the band rewards,
  Σ_i α_la r^z_i − β_la R_u Σ_i charged_i − β_ca R_c c, where ``charge`` says whether the
  prescribed a_i or only the applied c·a_i are charged (the Gymnasium view charges the applied
  depth, as docs/env.md documents; the multi-agent env charges the prescription).

The weights are the paper's defaults (§5.2); :class:`~scmarl.envs.irrigation.IrrigationEnvConfig`
and :class:`~scmarl.control.mpc.MPCConfig` take them from here. The functions keep the exact
order of operations of the code they replaced, so the same inputs give the same bits.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from scmarl.settings.env import (
    DEFAULT_ALPHA_CA,
    DEFAULT_ALPHA_LA,
    DEFAULT_BETA_CA,
    DEFAULT_BETA_LA,
    DEFAULT_Q_HI,
    DEFAULT_Q_LO,
    DEFAULT_R_C,
    DEFAULT_R_U,
)

#: What :func:`single_agent_reward` charges R_u for: the prescribed a_i or the applied c·a_i.
AMOUNT_CHARGES = ("prescribed", "applied")


def band_reward(
    theta_rz: Tensor,
    nu_lo: Tensor | float,
    nu_hi: Tensor | float,
    *,
    q_lo: float = DEFAULT_Q_LO,
    q_hi: float = DEFAULT_Q_HI,
) -> Tensor:
    """The band reward r^z of each zone: a linear penalty outside [ν_lo, ν_hi], 0 inside.

    Args:
        theta_rz: successor root-zone water contents θ_RZ, ``[..., M]``.
        nu_lo: lower band edges ν_lo (``[M]`` or a number), broadcast against ``theta_rz``.
        nu_hi: upper band edges ν_hi, likewise.
        q_lo: weight Q_lo below the band.
        q_hi: weight Q_hi above the band.

    Returns:
        r^z, shaped and typed like ``theta_rz`` (≤ 0).

    Examples:
        >>> th = torch.tensor([0.19, 0.25, 0.30], dtype=torch.float64)
        >>> r = band_reward(th, 0.20, 0.28)  # 1e6·0.01 below, 0 inside, 1.2e6·0.02 above
        >>> [round(x, 6) for x in r.tolist()]
        [-10000.0, 0.0, -24000.0]
    """
    below = -q_lo * (theta_rz - nu_lo).abs()
    above = -q_hi * (theta_rz - nu_hi).abs()
    zero = torch.zeros_like(theta_rz)
    return torch.where(theta_rz < nu_lo, below, torch.where(theta_rz > nu_hi, above, zero))


def zone_reward(
    band: Tensor,
    amount_m: Tensor,
    *,
    r_u: float = DEFAULT_R_U,
    alpha_la: float = DEFAULT_ALPHA_LA,
    beta_la: float = DEFAULT_BETA_LA,
) -> Tensor:
    """A local agent's reward r_la,i = α_la r^z_i + β_la(−R_u a_i) (paper §4.2.3).

    Args:
        band: band rewards r^z, ``[..., M]`` (:func:`band_reward`).
        amount_m: the *prescribed* amounts a_i [m/day], same shape (not switched by c).
        r_u: cost R_u per m/day.
        alpha_la: weight α_la of the band reward.
        beta_la: weight β_la of the amount cost.

    Examples:
        >>> band = torch.tensor([-100.0, 0.0], dtype=torch.float64)
        >>> zone_reward(band, torch.tensor([0.0, 0.01], dtype=torch.float64)).tolist()
        [-100.0, -90.0]
    """
    return alpha_la * band + beta_la * (-r_u * amount_m)


def coordinator_reward(
    band: Tensor,
    c: Tensor,
    *,
    r_c: float = DEFAULT_R_C,
    alpha_ca: float = DEFAULT_ALPHA_CA,
    beta_ca: float = DEFAULT_BETA_CA,
) -> Tensor:
    """The coordinator's reward r_ca = α_ca Σ_i r^z_i + β_ca(−R_c c) (paper §4.3).

    Args:
        band: band rewards r^z, ``[..., M]``.
        c: the decisions c ∈ {0, 1}, ``[...]`` (floating).
        r_c: fixed cost R_c of an irrigation event.
        alpha_ca: weight α_ca of the summed band rewards.
        beta_ca: weight β_ca of the decision cost.

    Returns:
        ``[...]``: one reward per field.

    Examples:
        >>> band = torch.tensor([[-100.0, -300.0]], dtype=torch.float64)
        >>> coordinator_reward(band, torch.tensor([1.0], dtype=torch.float64)).tolist()
        [-1040.0]
    """
    return alpha_ca * band.sum(-1) + beta_ca * (-r_c * c)


def centralized_reward(
    zone_rewards: Sequence[Tensor],
    c: Tensor,
    *,
    r_c: float = DEFAULT_R_C,
    beta_ca: float = DEFAULT_BETA_CA,
) -> Tensor:
    """The centralized hybrid agent's reward Σ_i r_la,i − β_ca R_c c (docs/model.md).

    It is assembled from the local agents' rewards (:func:`zone_reward`, the prescribed a_i
    charged), summed zone by zone in the given order.

    Args:
        zone_rewards: the M zone rewards r_la,i, each ``[...]`` (e.g. ``[B, T, 1, 1]``).
        c: the decisions c, broadcastable against each zone reward.
        r_c: fixed cost R_c of an irrigation event.
        beta_ca: weight β_ca of the decision cost.

    Examples:
        >>> rs = [torch.tensor([-90.0]), torch.tensor([-10.0])]
        >>> centralized_reward(rs, torch.tensor([1.0])).tolist()
        [-1100.0]
    """
    total = sum(zone_rewards)
    return total - beta_ca * r_c * c


def single_agent_reward(
    band: Tensor,
    amount_m: Tensor,
    c: Tensor | int,
    *,
    charge: str = "prescribed",
    r_u: float = DEFAULT_R_U,
    r_c: float = DEFAULT_R_C,
    alpha_la: float = DEFAULT_ALPHA_LA,
    beta_la: float = DEFAULT_BETA_LA,
    beta_ca: float = DEFAULT_BETA_CA,
) -> Tensor:
    """One agent's scalar for a whole field: Σ_i α_la r^z_i − β_la R_u Σ_i charged_i − β_ca R_c c.

    With ``charge="prescribed"`` the amounts a_i are charged whatever c is, as the zone rewards
    and :func:`centralized_reward` do. With ``charge="applied"`` only the water applied, c·a_i, is
    charged: the Gymnasium view's documented reward (one agent chooses both c and a_i, so a
    prescription that c switches off costs nothing). Since c ∈ {0, 1}, the applied depths
    themselves may be passed as ``amount_m`` with ``charge="applied"``.

    Args:
        band: band rewards r^z, ``[M]``.
        amount_m: the zone amounts [m/day], ``[M]``.
        c: the decision c ∈ {0, 1}.
        charge: ``"prescribed"`` or ``"applied"`` (:data:`AMOUNT_CHARGES`).
        r_u: cost R_u per m/day.
        r_c: fixed cost R_c of an irrigation event.
        alpha_la: weight α_la of the band rewards.
        beta_la: weight β_la of the amount cost.
        beta_ca: weight β_ca of the decision cost.

    Returns:
        A 0-dim tensor.

    Examples:
        >>> band = torch.tensor([-100.0, 0.0], dtype=torch.float64)
        >>> a = torch.tensor([0.01, 0.01], dtype=torch.float64)
        >>> float(single_agent_reward(band, a, 0)), float(single_agent_reward(band, a, 1))
        (-280.0, -1280.0)
        >>> float(single_agent_reward(band, a, 0, charge="applied"))
        -100.0
    """
    if charge not in AMOUNT_CHARGES:
        raise ValueError(f"charge must be one of {AMOUNT_CHARGES}, got {charge!r}")
    charged = c * amount_m if charge == "applied" else amount_m
    return alpha_la * band.sum() - beta_la * r_u * charged.sum() - beta_ca * r_c * c
