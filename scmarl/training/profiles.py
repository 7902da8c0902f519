"""Named training profiles: sets of :class:`~scmarl.training.TrainConfig` field values.

A profile fixes the PPO schedule and every hyperparameter that the schedules and the papers'
readings disagree on; everything else (algorithm, seed, device, logging, ...) keeps its own
default. Every profile sets the same fields (:data:`PROFILE_FIELDS`), so the default profile
(:data:`DEFAULT_PROFILE`) supplies the defaults of those ``TrainConfig`` fields, and changing
the default is a one-line change here.

Use ``TrainConfig.from_profile("fast", seed=3)`` or ``scmarl train --profile fast``; the
profile's name is recorded in ``TrainConfig.profile`` (and so in the run's ``config.json``).
See ``docs/training.md`` for how each paper setting maps onto Tensorforce and these fields.

Examples:
    >>> sorted(TRAINING_PROFILES), DEFAULT_PROFILE
    (['fast', 'legacy', 'paper'], 'fast')
    >>> TRAINING_PROFILES["paper"]["schedule"], TRAINING_PROFILES["legacy"]["schedule"]
    ('tensorforce', 'minibatch-epochs')
"""

from __future__ import annotations

from typing import Any

from scmarl.losses import defaults as ppo_defaults

#: Training episodes of one run (paper §5.2).
PAPER_EPISODES = 9800
#: Parallel fields per update: Tensorforce's ``batch_size`` (episodes per update), which the
#: paper (§5.2) calls "minibatch size 64"; one collection holds one episode per field.
PAPER_NUM_ENVS = 64
#: Days per episode: Tensorforce's ``max_episode_timesteps`` (paper §5.2: time horizon 30).
PAPER_EPISODE_DAYS = 30
#: Tensorforce's critic loss is 0.5·(value − target)²; torchrl's ``"l2"`` is the plain squared
#: error (``mse_loss``, mean over the transitions), so the coefficient is 0.5.
TENSORFORCE_CRITIC_LOSS = "l2"
#: Weight of :data:`TENSORFORCE_CRITIC_LOSS` that makes it 0.5·(value − target)².
TENSORFORCE_CRITIC_COEFF = 0.5

# The paper (§5.2) as Tensorforce 0.6 PPO ran it: its stated values plus the Tensorforce
# defaults it does not override (no advantage normalisation, no gradient clipping, critic loss
# 0.5·squared error, inputs linearly normalised to [−2, 2]), with raw rewards.
_PAPER: dict[str, Any] = {
    "schedule": "tensorforce",
    "optimization_steps": ppo_defaults.DEFAULT_OPTIMIZATION_STEPS,
    "subsampling_fraction": ppo_defaults.DEFAULT_SUBSAMPLING_FRACTION,
    # Unused by the "tensorforce" schedule; the paper's words read the SB3 / CleanRL way, so
    # that ``schedule="minibatch-epochs"`` on top of this profile gives that reading.
    "minibatch_size": ppo_defaults.DEFAULT_MINIBATCH_SIZE,
    "epochs": ppo_defaults.DEFAULT_EPOCHS,
    "num_envs": PAPER_NUM_ENVS,
    "episodes": PAPER_EPISODES,
    "episode_days": PAPER_EPISODE_DAYS,
    "lr": ppo_defaults.DEFAULT_LR,
    "gamma": ppo_defaults.DEFAULT_GAMMA,
    "lmbda": ppo_defaults.DEFAULT_LMBDA,
    "clip_epsilon": ppo_defaults.DEFAULT_CLIP_EPSILON,
    "entropy_coeff": ppo_defaults.DEFAULT_ENTROPY_COEFF,
    "normalize_advantage": False,
    "max_grad_norm": None,
    "critic_loss": TENSORFORCE_CRITIC_LOSS,
    "critic_coeff": TENSORFORCE_CRITIC_COEFF,
    "reward_scale": ppo_defaults.DEFAULT_REWARD_SCALE,
    "observation_scaling": True,
}

#: Profile name → ``TrainConfig`` field values (every profile sets :data:`PROFILE_FIELDS`).
TRAINING_PROFILES: dict[str, dict[str, Any]] = {
    # The paper's own training (see ``_PAPER``).
    "paper": _PAPER,
    # The paper's schedule (same cost per update) with the settings that learn more per episode
    # here: a larger learning rate, rewards scaled to order 1, normalised advantages, gradient
    # clipping and a smooth-L1 critic loss. At 9,800 episodes (3 seeds each) it beat "paper" on
    # the validation episodes of every seed (benchmarks/README.md, "Training profiles"), so it
    # is the default.
    "fast": {
        **_PAPER,
        "lr": 3e-4,
        "reward_scale": 1e-3,
        "normalize_advantage": True,
        "max_grad_norm": 1.0,
        "critic_loss": "smooth_l1",
        "critic_coeff": 1.0,
    },
    # The trainer's behaviour before the schedules existed: the paper's words read the SB3 /
    # CleanRL way (minibatches of 64 transitions, 20 epochs: 600 steps per update), normalised
    # advantages, gradient clipping at 1 and a smooth-L1 critic loss.
    "legacy": {
        **_PAPER,
        "schedule": "minibatch-epochs",
        "normalize_advantage": ppo_defaults.DEFAULT_NORMALIZE_ADVANTAGE,
        "max_grad_norm": ppo_defaults.DEFAULT_MAX_GRAD_NORM,
        "critic_loss": ppo_defaults.DEFAULT_CRITIC_LOSS,
        "critic_coeff": ppo_defaults.DEFAULT_CRITIC_COEFF,
    },
}
#: The profile whose values are the ``TrainConfig`` defaults (and ``scmarl train``'s default):
#: the one that learned best at the paper's budget on validation episodes (docs/training.md).
DEFAULT_PROFILE = "fast"
#: The valid profile names.
PROFILE_NAMES = tuple(TRAINING_PROFILES)
#: The ``TrainConfig`` fields every profile sets.
PROFILE_FIELDS = tuple(_PAPER)
