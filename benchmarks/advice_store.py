"""Benchmark of the advice store (``scmarl/advice/store.py``): speed, two writers, SIGKILL.

1. **One writer.** ``--writes`` calls of :meth:`AdviceStore.record_day` with new inputs each time
   (``--state-bytes`` of EKF state), one process: the median and 90th percentile time per call;
   then the same inputs again (the call that finds the stored day and writes nothing).
2. **Two writers at once.** Two processes, started together on one new store (its creation and
   the field's registration race too), each record ``--concurrent-writes`` new versions of the
   same field's days, and both record the same ``--races`` (day, inputs) pairs. Reported: rows
   written (expected 2 × N + races), integrity, wall time, how often the write lock passed from
   one writer to the other, and whether every day's versions run 1..k.
3. **SIGKILL.** ``--kills`` times: a process loops recording rows of ``--kill-state-bytes`` of
   state (the state's SHA-256 and length in the advice) and is killed with SIGKILL after a
   random delay. After each: integrity, rows present, rows whole (their state matches the hash
   and length), and whether every write the process reported done is there.

The databases go in a folder created under ``--dir`` (default: the current directory) and
removed afterwards (``--keep`` keeps it). The default run takes about 10-30 s on 2 cores.

Usage::

    python benchmarks/advice_store.py
    python benchmarks/advice_store.py --writes 500 --kills 10 --out-json store.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import random
import shutil
import signal
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import closing
from datetime import date, timedelta
from pathlib import Path

from scmarl.advice.store import AdviceStore
from scmarl.io import atomic_write_text

REPO = Path(__file__).resolve().parents[1]
FIELD = hashlib.sha256(b"benchmark field").hexdigest()
DAY0 = date(2026, 5, 1)

WRITER = r"""
import hashlib, json, sys, time
from datetime import date, timedelta
from pathlib import Path
from scmarl.advice.store import AdviceStore

path, who, go, field_id = sys.argv[1], sys.argv[2], Path(sys.argv[3]), sys.argv[4]
writes, races, state_bytes = map(int, sys.argv[5:8])
sha = lambda text: hashlib.sha256(text.encode()).hexdigest()
Path(f"{go}.{who}").touch()
while not go.exists():
    time.sleep(0.0005)
store = AdviceStore(path, timeout_s=120)
store.register_field(field_id, "bench", "zone\nz1\n", ["z1"])
Path(f"{go}.{who}.open").touch()
while not all(Path(f"{go}.{w}.open").exists() for w in "ab"):
    time.sleep(0.0005)
out = {"own": 0, "race": 0, "start": time.time()}
for i in range(writes):
    if i < races:
        _, c = store.record_day(field_id, date(2027, 1, 1) + timedelta(i), sha(f"race{i}"),
                                b"race", {"race": i})
        out["race"] += c
    _, c = store.record_day(field_id, date(2026, 5, 1) + timedelta(i % 20), sha(f"{who}{i}"),
                            bytes(state_bytes), {"who": who, "i": i})
    out["own"] += c
out["end"] = time.time()
store.close()
print(json.dumps(out))
"""

KILLED = r"""
import hashlib, os, sys
from datetime import date, timedelta
from scmarl.advice.store import AdviceStore

path, field_id, size = sys.argv[1], sys.argv[2], int(sys.argv[3])
store = AdviceStore(path)
i = 0
while True:
    state = os.urandom(size)
    digest = hashlib.sha256(state).hexdigest()
    record, _ = store.record_day(field_id, date(2026, 5, 1) + timedelta(i % 5), digest, state,
                                 {"sha256": digest, "length": size})
    print(record.day.isoformat(), record.version, flush=True)
    i += 1
"""


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _env() -> dict:
    return os.environ | {"PYTHONPATH": str(REPO)}


def _integrity(path: Path) -> str:
    with closing(sqlite3.connect(str(path))) as conn:
        return "\n".join(r[0] for r in conn.execute("PRAGMA integrity_check"))


def _versions_contiguous(conn: sqlite3.Connection, where: str = "1") -> bool:
    rows = conn.execute(
        f"SELECT day, version FROM days WHERE {where} ORDER BY day, version"
    ).fetchall()
    by_day: dict[str, list[int]] = {}
    for day, version in rows:
        by_day.setdefault(day, []).append(version)
    return all(v == list(range(1, len(v) + 1)) for v in by_day.values())


def bench_one_writer(folder: Path, writes: int, state_bytes: int) -> dict:
    """Part 1: time per record_day (new inputs), then per repeated call (same inputs)."""
    path = folder / "one.sqlite"
    state = os.urandom(state_bytes)
    new, same = [], []
    with AdviceStore(path) as store:
        store.register_field(FIELD, "bench", "zone\nz1\n", ["z1"])
        for i in range(writes):
            t = time.perf_counter()
            store.record_day(FIELD, DAY0 + timedelta(i), _sha(str(i)), state, {"mm": 1.0 * i})
            new.append(time.perf_counter() - t)
        for i in range(writes):
            t = time.perf_counter()
            _, created = store.record_day(FIELD, DAY0 + timedelta(i), _sha(str(i)), state, {})
            same.append(time.perf_counter() - t)
            assert not created
        integrity = store.integrity_check()
    return {
        "writes": writes,
        "state_bytes": state_bytes,
        "new_inputs_median_ms": 1e3 * statistics.median(new),
        "new_inputs_p90_ms": 1e3 * statistics.quantiles(new, n=10)[-1],
        "same_inputs_median_ms": 1e3 * statistics.median(same),
        "integrity": integrity,
    }


def bench_two_writers(folder: Path, writes: int, races: int, state_bytes: int) -> dict:
    """Part 2: two processes writing the same field of one new store at once."""
    path, go = folder / "two.sqlite", folder / "go"
    args = [str(path), "", str(go), FIELD, str(writes), str(races), str(state_bytes)]
    procs = []
    for who in "ab":
        args[1] = who
        procs.append(
            subprocess.Popen(
                [sys.executable, "-c", WRITER, *args],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                env=_env(),
            )
        )
    while not all(Path(f"{go}.{w}").exists() for w in "ab"):
        if any(p.poll() is not None for p in procs):
            raise RuntimeError(f"a writer failed: {procs[0].stderr.read()}")
        time.sleep(0.005)
    t0 = time.perf_counter()
    go.touch()
    results = []
    for p in procs:
        out, err = p.communicate()
        if p.returncode != 0:
            raise RuntimeError(f"a writer failed: {err}")
        results.append(json.loads(out))
    wall = time.perf_counter() - t0
    with closing(sqlite3.connect(str(path))) as conn:
        rows = conn.execute("SELECT count(*) FROM days").fetchone()[0]
        race_rows = conn.execute("SELECT count(*) FROM days WHERE day >= '2027'").fetchone()[0]
        writers = [
            json.loads(a)["who"]
            for (a,) in conn.execute("SELECT advice FROM days WHERE day < '2027' ORDER BY id")
        ]
        contiguous = _versions_contiguous(conn)
    return {
        "writes_per_process": writes,
        "races": races,
        "rows_written": rows,
        "rows_expected": 2 * writes + races,
        "race_rows": race_rows,
        "race_rows_created_by_the_two": sum(r["race"] for r in results),
        "versions_contiguous": contiguous,
        "integrity": _integrity(path),
        "wall_s": wall,
        "rows_per_s": rows / wall,
        "overlapped": max(r["start"] for r in results) < min(r["end"] for r in results),
        "lock_handoffs": sum(a != b for a, b in zip(writers, writers[1:], strict=False)),
    }


def bench_kills(folder: Path, kills: int, state_bytes: int, max_delay_s: float, seed: int) -> dict:
    """Part 3: a writer of large rows SIGKILLed ``kills`` times at random moments."""
    path = folder / "kill.sqlite"
    with AdviceStore(path) as store:
        store.register_field(FIELD, "bench", "zone\nz1\n", ["z1"])
    rng = random.Random(seed)
    reps = []
    for _ in range(kills):
        proc = subprocess.Popen(
            [sys.executable, "-c", KILLED, str(path), FIELD, str(state_bytes)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=_env(),
        )
        first = proc.stdout.readline()
        if not first:
            raise RuntimeError(f"the writer failed: {proc.stderr.read()}")
        delay = rng.uniform(0.0, max_delay_s)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        out, _ = proc.communicate()
        reported = {tuple(x.split()) for x in [first, *out.splitlines()] if x.count(" ") == 1}
        integrity = _integrity(path)
        whole = 0
        with closing(sqlite3.connect(str(path))) as conn:
            rows = conn.execute("SELECT day, version, inputs_sha256, state, advice FROM days")
            present = set()
            total = 0
            for day, version, inputs, state, advice in rows:
                a = json.loads(advice)
                ok = len(state) == a["length"] and hashlib.sha256(state).hexdigest() == inputs
                whole += ok and a["sha256"] == inputs
                present.add((day, str(version)))
                total += 1
            contiguous = _versions_contiguous(conn)
        with AdviceStore(path) as store:  # it opens as usual after the kill
            reopened = store.integrity_check()
        reps.append(
            {
                "killed_after_s": round(delay, 3),
                "rows_present": total,
                "rows_whole": whole,
                "reported_writes_missing": len(reported - present),
                "versions_contiguous": contiguous,
                "integrity": integrity,
                "integrity_after_reopening": reopened,
            }
        )
    return {"kills": kills, "state_bytes": state_bytes, "repetitions": reps}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--writes", type=int, default=500, help="record_day calls timed")
    parser.add_argument("--state-bytes", type=int, default=32768, help="EKF state per row")
    parser.add_argument("--concurrent-writes", type=int, default=1000, help="per process")
    parser.add_argument("--races", type=int, default=30, help="same (day, inputs) by both")
    parser.add_argument("--kills", type=int, default=5, help="SIGKILL repetitions")
    parser.add_argument("--kill-state-bytes", type=int, default=1 << 20)
    parser.add_argument("--max-kill-delay", type=float, default=0.5, help="seconds")
    parser.add_argument("--seed", type=int, default=0, help="of the kill delays")
    parser.add_argument("--dir", type=Path, default=Path.cwd(), help="where the folder goes")
    parser.add_argument("--keep", action="store_true", help="keep the databases")
    parser.add_argument("--out-json", type=Path, default=None)
    args = parser.parse_args(argv)

    folder = Path(tempfile.mkdtemp(prefix="advice-store-bench-", dir=args.dir))
    try:
        t0 = time.perf_counter()
        one = bench_one_writer(folder, args.writes, args.state_bytes)
        print(
            f"one writer: {one['writes']} record_day calls, {one['state_bytes']} B of state: "
            f"median {one['new_inputs_median_ms']:.2f} ms, p90 {one['new_inputs_p90_ms']:.2f} "
            f"ms; same inputs again (nothing written): median "
            f"{one['same_inputs_median_ms']:.2f} ms; integrity {one['integrity']}"
        )
        two = bench_two_writers(folder, args.concurrent_writes, args.races, args.state_bytes)
        print(
            f"two writers x {two['writes_per_process']} writes + {two['races']} same-input "
            f"races: {two['rows_written']} rows (expected {two['rows_expected']}), race rows "
            f"{two['race_rows']} (created {two['race_rows_created_by_the_two']}), versions "
            f"contiguous {two['versions_contiguous']}, integrity {two['integrity']}, "
            f"{two['wall_s']:.2f} s ({two['rows_per_s']:.0f} rows/s), overlapped "
            f"{two['overlapped']}, lock handoffs {two['lock_handoffs']}"
        )
        kills = bench_kills(
            folder, args.kills, args.kill_state_bytes, args.max_kill_delay, args.seed
        )
        print(f"SIGKILL x {kills['kills']}, {kills['state_bytes']} B of state per row:")
        for i, r in enumerate(kills["repetitions"], 1):
            print(
                f"  {i}: killed after {r['killed_after_s']:.3f} s: {r['rows_present']} rows "
                f"present, {r['rows_whole']} whole, {r['reported_writes_missing']} reported "
                f"writes missing, versions contiguous {r['versions_contiguous']}, integrity "
                f"{r['integrity']} (reopened: {r['integrity_after_reopening']})"
            )
        total = time.perf_counter() - t0
        print(f"total {total:.1f} s")
    finally:
        if args.keep:
            print(f"databases kept in {folder}")
        else:
            shutil.rmtree(folder, ignore_errors=True)
    result = {
        "machine": {
            "python": platform.python_version(),
            "sqlite": sqlite3.sqlite_version,
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
        },
        "one_writer": one,
        "two_writers": two,
        "sigkill": kills,
        "total_s": total,
    }
    if args.out_json is not None:
        atomic_write_text(args.out_json, json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
