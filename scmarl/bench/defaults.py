"""Defaults of ``scmarl bench solver`` and ``scmarl bench env``, importable without torch."""

# scmarl bench solver (scmarl.bench.solver)
#: Batch sizes of the torch solver (issue "Foundation").
BENCHMARK_BATCH_SIZES = (1, 64, 1024, 4096)
#: Simulated days per solver measurement.
SOLVER_BENCH_DAYS = 6
#: Columns run one at a time with LSODA for the baseline.
SOLVER_BASELINE_COLUMNS = 3
#: Floating dtypes timed by default.
SOLVER_BENCH_DTYPES = ("float64", "float32")

# scmarl bench env (scmarl.bench.env)
#: Batch sizes measured by default.
ENV_BENCH_BATCH_SIZES = (1, 64, 1024)
#: Timed steps per batch size (after the warm-up steps).
ENV_BENCH_STEPS = 3
#: Untimed warm-up steps per batch size.
ENV_BENCH_WARMUP = 1
