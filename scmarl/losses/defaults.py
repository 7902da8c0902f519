"""Defaults of the per-group PPO (:mod:`scmarl.losses.ppo`), importable without torch.

The command line (``scmarl train --help``) and :class:`~scmarl.training.TrainConfig` read these
values without importing torch; :mod:`scmarl.losses.ppo` re-exports every one of them, so
``scmarl.losses.ppo.DEFAULT_LR`` and ``scmarl.losses.defaults.DEFAULT_LR`` are the same object.
Paper settings (§5.2) are the defaults: lr 1e-5, γ 0.99, λ 0.97, clip 0.25, entropy coefficient
0.01.

Examples:
    >>> DEFAULT_LR, DEFAULT_GAMMA, SCHEDULES
    (1e-05, 0.99, ('tensorforce', 'minibatch-epochs'))
"""

from __future__ import annotations

#: Learning rate of every actor and critic (paper §5.2).
DEFAULT_LR = 1e-5
#: The PPO optimisation schedules: ``"tensorforce"``
#: (:func:`~scmarl.losses.ppo.ppo_update_subsampled`) and ``"minibatch-epochs"``
#: (:func:`~scmarl.losses.ppo.ppo_update`).
SCHEDULES = ("tensorforce", "minibatch-epochs")
#: Transitions per minibatch of the ``"minibatch-epochs"`` schedule (paper §5.2 "minibatch size
#: 64", read the SB3 / CleanRL way).
DEFAULT_MINIBATCH_SIZE = 64
#: Passes over each batch of the ``"minibatch-epochs"`` schedule (paper §5.2 "20 epochs").
DEFAULT_EPOCHS = 20
#: Optimisation steps per update of the ``"tensorforce"`` schedule: Tensorforce 0.6 PPO
#: ``multi_step``, which the paper (§5.2) sets to 20 ("20 epochs").
DEFAULT_OPTIMIZATION_STEPS = 20
#: Fraction of the batch's timesteps each ``"tensorforce"`` step is taken on: Tensorforce 0.6
#: PPO ``subsampling_fraction``, whose default (0.33) the paper does not override.
DEFAULT_SUBSAMPLING_FRACTION = 0.33
#: Discount factor γ (paper §5.2).
DEFAULT_GAMMA = 0.99
#: GAE λ (paper §5.2).
DEFAULT_LMBDA = 0.97
#: PPO clipping parameter ε (paper §5.2).
DEFAULT_CLIP_EPSILON = 0.25
#: Entropy coefficient (paper §5.2).
DEFAULT_ENTROPY_COEFF = 0.01
#: Weight of the critic loss in each group's loss.
DEFAULT_CRITIC_COEFF = 1.0
#: Critic loss type (``"l1"``, ``"l2"``, ``"smooth_l1"``); smooth-L1 is robust to the large returns.
DEFAULT_CRITIC_LOSS = "smooth_l1"
#: Normalise advantages per minibatch (not stated by the paper; standard PPO practice).
DEFAULT_NORMALIZE_ADVANTAGE = True
#: Gradient-norm clipping threshold per group (``None``: no clipping).
DEFAULT_MAX_GRAD_NORM = 1.0
#: Fixed multiplier applied to the rewards the learner sees (1.0: the paper's raw rewards).
DEFAULT_REWARD_SCALE = 1.0
#: Critic loss types of torchrl's ``ClipPPOLoss`` (``loss_critic_type``).
CRITIC_LOSSES = ("l1", "l2", "smooth_l1")
#: How c⁺ of the SCMARL successor zone states is drawn: the coordinator's ``"mode"`` or a
#: ``"sample"`` (the keys of :data:`scmarl.losses.ppo.NEXT_DECISION_CHOICES`).
NEXT_DECISIONS = ("mode", "sample")
