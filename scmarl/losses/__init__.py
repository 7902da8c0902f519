"""Per-group PPO loss composition (see :mod:`scmarl.losses.ppo`).

The defaults come from :mod:`scmarl.losses.defaults` (no torch); the losses and updates are
served lazily from :mod:`scmarl.losses.ppo` on first access, so importing a light submodule
(``scmarl.losses.defaults``) does not import torch.
"""

from scmarl.losses.defaults import (
    DEFAULT_CLIP_EPSILON,
    DEFAULT_ENTROPY_COEFF,
    DEFAULT_EPOCHS,
    DEFAULT_GAMMA,
    DEFAULT_LMBDA,
    DEFAULT_LR,
    DEFAULT_MINIBATCH_SIZE,
    DEFAULT_OPTIMIZATION_STEPS,
    DEFAULT_SUBSAMPLING_FRACTION,
    SCHEDULES,
)

#: Names served lazily from :mod:`scmarl.losses.ppo` (it imports torch and torchrl).
_PPO_EXPORTS = (
    "GroupLoss",
    "StackedClipPPOLoss",
    "clip_grad_norm_per_agent",
    "compute_advantages",
    "evaluate_losses",
    "make_group_losses",
    "make_optimisers",
    "ppo_update",
    "ppo_update_subsampled",
)


def __getattr__(name: str):
    if name in _PPO_EXPORTS:
        from scmarl.losses import ppo

        return getattr(ppo, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "DEFAULT_CLIP_EPSILON",
    "DEFAULT_ENTROPY_COEFF",
    "DEFAULT_EPOCHS",
    "DEFAULT_GAMMA",
    "DEFAULT_LMBDA",
    "DEFAULT_LR",
    "DEFAULT_MINIBATCH_SIZE",
    "DEFAULT_OPTIMIZATION_STEPS",
    "DEFAULT_SUBSAMPLING_FRACTION",
    "SCHEDULES",
    *_PPO_EXPORTS,
]
