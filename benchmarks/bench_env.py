"""Benchmark of the irrigation environment: env steps/s vs the solver alone.

Usage: ``python benchmarks/bench_env.py [--batch-sizes 1 64 1024] [--steps 3] [--json]``.
The reusable function is :func:`scmarl.bench.env.run_env_benchmark`.
"""

from scmarl.bench.env import main, run_env_benchmark

__all__ = ["main", "run_env_benchmark"]

if __name__ == "__main__":
    main()
