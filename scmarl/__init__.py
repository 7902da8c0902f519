"""scmarl: semi-centralized multi-agent RL irrigation scheduling.

Subpackages:
    physics: batched, differentiable 1-D Richards solver and soil hydraulics.
    field: management zones and the Lethbridge preset (module ``scmarl.field``).
    dynamics: one day of a field's soil columns, the step function of every simulation.
    weather, crop: daily weather series, generator, crop coefficient, yield.
    envs, modules, losses: the TorchRL environment, policies and PPO losses.
"""

__version__ = "0.2.0"
