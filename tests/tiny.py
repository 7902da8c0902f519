"""Tiny training settings shared by the tests (seconds per run)."""

#: A training run of one tiny update (2 episodes of 2 days on 2 fields).
TINY_TRAIN = dict(
    episodes=2,
    num_envs=2,
    episode_days=2,
    steps_per_day=4,
    optimization_steps=1,
    logger="none",
    progress=False,
)
#: A training run of two tiny updates (4 episodes of 3 days on 2 fields).
TINY_RUNS = TINY_TRAIN | dict(episodes=4, episode_days=3)
