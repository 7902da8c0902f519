"""What a request will cost, estimated before any work starts, and the refusal of one the
machine cannot do (docs/reliability.md, "Unbounded work").

A command computes a :class:`Cost` from its sizes (episodes, days, zones, environments, seeds)
with the rates and sizes below, then calls :func:`check_cost`:

* above the memory this machine has free (:func:`available_memory_bytes`: the smaller of the
  system's available memory and the cgroup's limit), or above :data:`MAX_UNFORCED_SECONDS` of
  compute, the command stops with one line that states the estimate, unless ``--force``;
* above :data:`NOTE_ABOVE_SECONDS` it says how long it expects to take, then starts.

The rates are those of the 2-core reference machine (benchmarks/README.md), so an estimate is
the order of magnitude, not a promise: a faster machine or a GPU takes less.

Examples:
    >>> c = training_cost(episodes=9_800, episode_days=30, num_envs=64, zones=3, nodes=21)
    >>> round(c.seconds / 60), c.memory_bytes < 1e9
    (4, True)
    >>> huge = training_cost(episodes=10**23, episode_days=30, num_envs=64, zones=3, nodes=21)
    >>> check_cost(huge, "scmarl train", force=False)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    scmarl.cli_support.UserError: scmarl train would take about ... years ...
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from scmarl.cli_support import UserError

#: Zone-days simulated per second in training, all of it counted (collection, PPO, logging):
#: the paper profile's 9,800 episodes × 30 days × 3 zones in 3 min 55 s on the reference machine.
TRAINING_ZONE_DAYS_PER_SECOND = 3_750.0
#: Zone-days per second of a closed-loop season with the EKF (actual field, estimator, rules or
#: agents): 500 zones × 113 days in 38 s on the reference machine.
SEASON_ZONE_DAYS_PER_SECOND = 1_500.0
#: Bytes kept per environment, day and observed value in a training batch: float32 observation
#: and next observation, their scaled copies, with room for actions, values and advantages.
ROLLOUT_BYTES_PER_VALUE = 4 * 2 * 2 * 2
#: Bytes of solver state per column node (float64 heads, θ, conductivities, the Newton system).
SOLVER_BYTES_PER_NODE = 8 * 40
#: Bytes per network parameter: float32 weights, gradient and two Adam moments.
BYTES_PER_PARAMETER = 4 * 4
#: Compute above which a command is refused without ``--force`` [s] (one day).
MAX_UNFORCED_SECONDS = 24 * 3600.0
#: Compute above which a command says how long it expects to take [s].
NOTE_ABOVE_SECONDS = 3600.0
#: Share of the free memory a request may plan to use.
MEMORY_SHARE = 0.8


@dataclass(frozen=True)
class Cost:
    """An estimate of a request.

    Attributes:
        seconds: compute time on the reference machine [s].
        memory_bytes: peak memory beyond the interpreter's own [bytes].
        what: the sizes it was estimated from, in words.
    """

    seconds: float
    memory_bytes: float
    what: str

    def __add__(self, other: Cost) -> Cost:
        """Work done one after the other: times add, memory is the larger."""
        return Cost(
            self.seconds + other.seconds,
            max(self.memory_bytes, other.memory_bytes),
            f"{self.what}; {other.what}",
        )


def duration_text(seconds: float) -> str:
    """A duration in the largest unit that keeps it readable.

    Examples:
        >>> duration_text(42), duration_text(5400), duration_text(3 * 86400), duration_text(1e12)
        ('42 s', '1.5 hours', '3.0 days', '3.2e+04 years')
    """
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 2 * 3600:
        return f"{seconds / 60:.0f} min" if seconds < 3600 else f"{seconds / 3600:.1f} hours"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} hours"
    years = seconds / (365.25 * 86400)
    if years < 2:
        return f"{seconds / 86400:.1f} days"
    return f"{years:.1f} years" if years < 1e4 else f"{years:.1e} years"


def bytes_text(n: float) -> str:
    """A size in GB (or MB below one GB).

    Examples:
        >>> bytes_text(3.5e6), bytes_text(2.4e12)
        ('3.5 MB', '2400.0 GB')
    """
    return f"{n / 1e6:.1f} MB" if n < 1e9 else f"{n / 1e9:.1f} GB"


def network_parameters(inputs: int, hidden: tuple[int, ...], outputs: int) -> int:
    """Weights and biases of a fully connected network.

    Examples:
        >>> network_parameters(66, (64, 64), 2)
        8578
    """
    sizes = [inputs, *hidden, outputs]
    return sum((a + 1) * b for a, b in zip(sizes, sizes[1:], strict=False))


def training_cost(
    *,
    episodes: int,
    episode_days: int,
    num_envs: int,
    zones: int,
    nodes: int,
    hidden: tuple[int, ...] = (64, 64),
    extra_inputs: int = 3,
) -> Cost:
    """The cost of one training run (one seed).

    Args:
        episodes: training episodes (rounded up to whole batches of ``num_envs``).
        episode_days: days per episode.
        num_envs: fields simulated at once (the batch).
        zones: zones of the field (M).
        nodes: nodes of a zone's column (N).
        hidden: hidden layer sizes of every network.
        extra_inputs: observed values besides the profiles (weather, decision, forecast).
    """
    updates = math.ceil(episodes / num_envs)
    zone_days = float(updates) * num_envs * episode_days * zones
    # Coordinator: every profile; each zone agent: its profile; actor and critic each.
    observed = zones * nodes + extra_inputs + zones * (nodes + extra_inputs + 1)
    rollout = float(num_envs) * (episode_days + 1) * observed * ROLLOUT_BYTES_PER_VALUE
    solver = float(num_envs) * zones * nodes * SOLVER_BYTES_PER_NODE
    params = 2 * network_parameters(zones * nodes + extra_inputs, hidden, 2)
    params += 2 * zones * network_parameters(nodes + extra_inputs + 1, hidden, 2)
    memory = rollout + solver + params * BYTES_PER_PARAMETER
    what = f"{updates:,} updates × {num_envs:,} fields × {episode_days} days × {zones:,} zones"
    return Cost(zone_days / TRAINING_ZONE_DAYS_PER_SECOND, memory, what)


def season_cost(*, seasons: int, days: int, zones: int, nodes: int) -> Cost:
    """The cost of ``seasons`` closed-loop seasons (each scheduler and noise seed is one)."""
    zone_days = float(seasons) * days * zones
    memory = float(zones) * (nodes * SOLVER_BYTES_PER_NODE + 4 * nodes * nodes * 8) * 2
    what = f"{seasons:,} seasons × {days} days × {zones:,} zones"
    return Cost(zone_days / SEASON_ZONE_DAYS_PER_SECOND, memory, what)


def _cgroup_memory_left() -> float | None:
    """Bytes the cgroup (v2 or v1) still allows this process group, if it sets a limit."""
    for limit_file, used_file in (
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        (
            "/sys/fs/cgroup/memory/memory.limit_in_bytes",
            "/sys/fs/cgroup/memory/memory.usage_in_bytes",
        ),
    ):
        try:
            limit = Path(limit_file).read_text().strip()
            used = Path(used_file).read_text().strip()
        except OSError:
            continue
        if limit == "max" or not limit.isdigit() or not used.isdigit():
            return None
        if int(limit) >= 2**60:  # cgroup v1's "no limit"
            return None
        return float(int(limit) - int(used))
    return None


def available_memory_bytes() -> float:
    """Memory this process can still use: ``MemAvailable`` of ``/proc/meminfo`` (or the
    physical memory where that file is missing), capped by a cgroup limit.

    Examples:
        >>> available_memory_bytes() > 0
        True
    """
    free: float | None = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                free = float(line.split()[1]) * 1024
                break
    except OSError:
        pass
    if free is None:
        try:
            free = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
        except (ValueError, OSError, AttributeError):
            free = math.inf
    left = _cgroup_memory_left()
    return min(free, left) if left is not None else free


def check_cost(cost: Cost, command: str, *, force: bool, memory: float | None = None) -> None:
    """Refuse ``cost`` beyond the machine unless ``force``; note a long one on stderr.

    Args:
        cost: the estimate.
        command: the command, for the message (``"scmarl train"``).
        force: start anyway (``--force``).
        memory: free memory to compare with (default :func:`available_memory_bytes`).

    Raises:
        UserError: the estimate needs more memory than :data:`MEMORY_SHARE` of the free memory
            or more than :data:`MAX_UNFORCED_SECONDS`, and ``force`` is false.
    """
    free = available_memory_bytes() if memory is None else memory
    if not force:
        if cost.memory_bytes > MEMORY_SHARE * free:
            raise UserError(
                f"{command} would need about {bytes_text(cost.memory_bytes)} of memory "
                f"({cost.what}), and this machine has {bytes_text(free)} free: make it smaller "
                "(fewer fields at once, zones or days), or add --force to try anyway"
            )
        if cost.seconds > MAX_UNFORCED_SECONDS:
            raise UserError(
                f"{command} would take about {duration_text(cost.seconds)} ({cost.what}) at the "
                f"reference machine's rate, more than the "
                f"{duration_text(MAX_UNFORCED_SECONDS)} it starts without asking: make it "
                "smaller, or add --force to start it anyway"
            )
    if cost.seconds > NOTE_ABOVE_SECONDS:
        print(
            f"{command}: expect about {duration_text(cost.seconds)} ({cost.what}); progress is "
            "kept as it goes, Ctrl-C stops it",
            file=sys.stderr,
        )
