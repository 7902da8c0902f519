"""Test-wide settings and shared fixtures.

The batched solver issues many small tensor operations; on a 2-core machine intra-op threads
spin against each other (and against any other process) and slow them down by an order of
magnitude, so the tests run torch single-threaded.

The suite keeps out of the system temporary directory: :mod:`temp_hygiene` (registered here)
points it at a folder of pytest's basetemp for the session, and fails the run if entries
appear in the real one. Shared helpers (no fixtures) are in ``tests/helpers.py``.
"""

import pytest
import temp_hygiene
import torch

torch.set_num_threads(1)


def pytest_configure(config: pytest.Config) -> None:
    # A plugin rather than conftest code, so that its autouse fixture covers every item,
    # the doctests under scmarl/ included (a conftest's fixtures stop at its folder).
    if not config.pluginmanager.is_registered(temp_hygiene):
        config.pluginmanager.register(temp_hygiene, "temp_hygiene")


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


@pytest.fixture(scope="module")
def field():
    """The Lethbridge field (3 zones), once per module."""
    from scmarl.field import Field

    return Field.lethbridge()
