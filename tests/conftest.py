"""Test-wide settings.

The batched solver issues many small tensor operations; on a 2-core machine intra-op threads
spin against each other (and against any other process) and slow them down by an order of
magnitude, so the tests run torch single-threaded.
"""

import pytest
import torch

torch.set_num_threads(1)

#: Algorithms of the tiny trained runs shared by the scheduler and alignment tests.
TINY_RUN_ALGOS = ("scmarl", "dmarl", "centralized", "decentralized")


@pytest.fixture(scope="session")
def tiny_runs(tmp_path_factory) -> dict:
    """One tiny trained run folder per algorithm (a few seconds in all)."""
    from tiny import TINY_RUNS

    from scmarl.training import TrainConfig, train

    out = tmp_path_factory.mktemp("tiny_runs")
    config = TINY_RUNS | dict(out_dir=str(out))
    return {algo: train(TrainConfig(algo=algo, **config)).run_dir for algo in TINY_RUN_ALGOS}
