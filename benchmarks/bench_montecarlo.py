"""Benchmark: Monte Carlo throughput and peak memory at 10^4, 10^5 and 10^6 REVERB runs.

Each size runs in a fresh process, as `reverb-twin reproduce` runs one scheme: the shipped
REVERB policy, chunks of runs on the chosen backend, the episodes streamed in run order into a
Parquet table and a running summary. Per size it prints the runs per second of the Monte Carlo
itself (after an untimed warm-up that starts the workers) and their ratio to the smallest
size's (target: within 20% of 1, a cost linear in the runs), the wall time of the whole process
(start-up and pool included) and its peak memory, the driver and its workers together (target
at 10^6: <= 5 min and <= 2 GiB on the 2-core machine).

Peak memory is the largest sum, sampled every 0.2 s, of the proportional set size (PSS: shared
pages split between the processes that share them) of the process and all its descendants; the
kernel's own peaks (getrusage) of the driver and of its largest worker are printed beside it.

    .venv/bin/python benchmarks/bench_montecarlo.py [--sizes 10000 100000 1000000]
        [--workers 2] [--backend local|dask] [--scheme reverb] [--chunk-runs 4096] [--quick]

On one worker in this process it also prints the CPU seconds of the Monte Carlo and their
ratio, which other processes on a shared machine disturb far less than the wall time.
``--quick``: sizes 64 and 256 in chunks of 64 runs: that it runs and prints its ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path


class MemorySampler:
    """The peak, over time, of the summed memory of this process and its descendants."""

    def __init__(self, interval: float = 0.2) -> None:
        self.interval = interval
        self.peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> MemorySampler:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while True:
            self.peak = max(self.peak, sum(_memory(p) for p in _family(os.getpid())))
            if self._stop.wait(self.interval):
                return


def _family(root: int) -> list[int]:
    """``root`` and every process descended from it, from /proc."""
    parent: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:  # it ended meanwhile
                continue
            parent[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    family, grew = {root}, True
    while grew:
        more = {pid for pid, ppid in parent.items() if ppid in family} - family
        family |= more
        grew = bool(more)
    return sorted(family)


def _memory(pid: int) -> int:
    """The PSS of a process in bytes (its RSS where smaps_rollup is unavailable); 0 if gone."""
    for name, key in (("smaps_rollup", "Pss:"), ("status", "VmRSS:")):
        try:
            for line in Path(f"/proc/{pid}/{name}").read_text().splitlines():
                if line.startswith(key):
                    return int(line.split()[1]) * 1024
        except OSError:
            continue
    return 0


def measure(runs: int, backend_name: str, workers: int, scheme: str, chunk_runs: int) -> dict:
    """One Monte Carlo job of ``runs`` runs, streamed as reproduce streams it; its figures."""
    from reverb_twin.agents import load_policy, shipped_policy_path
    from reverb_twin.core.loading import load_config
    from reverb_twin.results import storage
    from reverb_twin.simulation.backends import make_backend
    from reverb_twin.simulation.montecarlo import run_monte_carlo
    from reverb_twin.stats.metrics import RunningSummary

    with MemorySampler() as memory:
        config = load_config()
        policy = load_policy(shipped_policy_path(scheme, config.plant.name), config, scheme)
        in_process = backend_name == "local" and workers == 1
        backend = None if in_process else make_backend(backend_name, workers)
        # Warm up, untimed: the workers start and load the policy, first calls are paid.
        run_monte_carlo(scheme, policy, config, 8 * workers, progress=False, chunk_runs=8)
        if backend is not None:
            run_monte_carlo(
                scheme, policy, config, 8 * workers, progress=False, chunk_runs=8, backend=backend
            )
        summary = RunningSummary()
        with tempfile.TemporaryDirectory() as folder:
            with storage.episode_writer(Path(folder) / "episodes.parquet") as writer:

                def take(columns):
                    writer.write(columns)
                    summary.add(columns)

                started, cpu_started = time.perf_counter(), time.process_time()
                run_monte_carlo(
                    scheme,
                    policy,
                    config,
                    runs,
                    progress=False,
                    chunk_runs=chunk_runs,
                    backend=backend,
                    on_chunk=take,
                )
                seconds = time.perf_counter() - started
                cpu_seconds = time.process_time() - cpu_started
            parquet_bytes = (Path(folder) / "episodes.parquet").stat().st_size
        if backend is not None:
            backend.close()
    result = summary.result()[scheme]
    return {
        "runs": runs,
        "seconds": seconds,
        "cpu_seconds": cpu_seconds if in_process else float("nan"),
        "peak_bytes": memory.peak,
        "driver_maxrss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "worker_maxrss": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024,
        "parquet_bytes": parquet_bytes,
        "n_runs": result["n_runs"],
        "success_rate": result["success_rate"]["mean"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10**4, 10**5, 10**6])
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--backend", choices=("local", "dask"), default="local")
    parser.add_argument("--scheme", default="reverb")
    parser.add_argument("--chunk-runs", type=int, default=4096)
    parser.add_argument("--quick", action="store_true", help="a small run: does it still work")
    parser.add_argument("--one", action="store_true", help=argparse.SUPPRESS)  # a child's run
    args = parser.parse_args()
    if args.quick:
        args.sizes, args.chunk_runs = [64, 256], 64
    if args.one:
        figures = measure(args.sizes[0], args.backend, args.workers, args.scheme, args.chunk_runs)
        print(json.dumps(figures))
        return
    print(
        f"{args.scheme}, shipped policy, backend {args.backend}, {args.workers} worker(s), "
        f"chunks of {args.chunk_runs} runs"
    )
    print(
        f"{'runs':>9} {'MC [s]':>8} {'runs/s':>8} {'ratio':>6} {'CPU [s]':>8} {'ratio':>6} "
        f"{'wall [s]':>9} {'peak [MiB]':>10} {'driver':>7} {'worker':>7} {'success':>7}"
    )
    first = first_cpu = None
    costs = []
    for size in args.sizes:
        command = [sys.executable, __file__, "--one", "--sizes", str(size)]
        command += ["--workers", str(args.workers), "--backend", args.backend]
        command += ["--scheme", args.scheme, "--chunk-runs", str(args.chunk_runs)]
        started = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True, check=True)
        wall = time.perf_counter() - started
        figures = json.loads(done.stdout.strip().splitlines()[-1])
        if figures["n_runs"] != size:
            raise SystemExit(f"{size} runs asked, {figures['n_runs']} summarized")
        rate, cpu_rate = size / figures["seconds"], size / figures["cpu_seconds"]
        first, first_cpu = first or rate, first_cpu or cpu_rate
        costs.append((size, figures["seconds"] / size, figures["cpu_seconds"] / size))
        mib = 2**20
        print(
            f"{size:>9} {figures['seconds']:>8.1f} {rate:>8.0f} {rate / first:>6.2f} "
            f"{figures['cpu_seconds']:>8.1f} {cpu_rate / first_cpu:>6.2f} "
            f"{wall:>9.1f} {figures['peak_bytes'] / mib:>10.0f} "
            f"{figures['driver_maxrss'] / mib:>7.0f} {figures['worker_maxrss'] / mib:>7.0f} "
            f"{figures['success_rate']:>7.3f}"
        )
    print("ratio: runs/s against the smallest size (target 0.8-1.2); peak: PSS of driver and")
    print("workers together; driver, worker: the kernel's max RSS of the driver, largest worker")
    (small, wall_small, cpu_small), (large, wall_large, cpu_large) = costs[0], costs[-1]
    print(
        f"cost per run at {small:,} runs / at {large:,}: {wall_small / wall_large:.2f}x wall, "
        f"{cpu_small / cpu_large:.2f}x CPU (target 0.8-1.2x)"
    )


if __name__ == "__main__":
    main()
