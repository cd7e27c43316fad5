"""Latency of the service's ``/reference`` under concurrent clients, against a live server on loopback.

Starts ``hybridopt serve`` on a copy of the shipped libraries (a free 127.0.0.1 port) and waits until the
server's background ``hybridopt verify`` of the copy has finished, so that the measurement is of serving alone.
Then CLIENTS client processes, each with its own httpx client and one keep-alive connection, ask for the
reference at a random speed of the library (an interpolated answer is computed for every request; the nearest
gait's is computed once per gait and its speed written into each answer) for SECONDS, at most MAX_REQUESTS
requests per client. Processes, not threads: clients in threads of one process share its interpreter lock, and
their queueing there would be counted as the server's latency.

Prints, per request kind, p50, p99 and the largest latency, the error count (any answer but 200, or a failed
connection), the CPU time per request of the server process and of the clients (all client processes together),
which share the machine's cores, the cores that the server and clients kept busy and those that other work on the
machine kept busy meanwhile; and the load average before and after.

    python benchmarks/serve.py [--library g1_run] [--clients 8] [--seconds 20] [--format json]
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import multiprocessing as mp
import os
import queue
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MAX_REQUESTS = 100_000  # per client: the loop is bounded in count as well as in time
SETUP_TIMEOUT = 60.0  # s, for the requests outside the measurement (a loaded machine answers them slowly)
VERIFY_TIMEOUT = 900.0  # s, the longest wait for the server's verification of the served copy


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(directory: Path, port: int) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-m", "hybridopt.cli", "serve", str(directory), "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"http://127.0.0.1:{port}/health").status_code == 200:
                return proc
        time.sleep(0.2)
    proc.kill()
    raise RuntimeError("the server did not start")


def wait_verified(url: str, library: str) -> dict:
    """The library's metadata once its verification is no longer pending (the check runs in a process of its
    own, which would otherwise compete with the server during the first seconds of the measurement)."""
    deadline = time.monotonic() + VERIFY_TIMEOUT
    while True:
        meta = httpx.get(f"{url}/libraries/{library}", timeout=SETUP_TIMEOUT).json()
        if meta["verification"]["state"] != "pending" or time.monotonic() > deadline:
            return meta
        time.sleep(1.0)


@dataclass(frozen=True)
class Load:
    """What every client asks: the path, the fixed query, the speed range and the measurement window."""

    url: str
    path: str
    query: str
    lo: float
    hi: float
    start: float  # time.time() at which the measurement starts (a clock shared by processes)
    stop: float


def client_process(load: Load, seed: int, results: mp.Queue) -> None:
    """One client: a keep-alive connection, requests back to back in the window; puts (latencies, errors, CPU s)
    on ``results``. The query string is written out here once per request (the exact repr of the speed), so the
    client's own cost is one URL for httpx to parse."""
    rng = random.Random(seed)
    latencies: list[float] = []
    errors = 0
    with httpx.Client(base_url=load.url, timeout=10) as http:
        http.get(f"{load.path}?speed={load.lo!r}&{load.query}").read()  # the connection, before the window
        time.sleep(max(0.0, load.start - time.time()))
        cpu = time.process_time()
        for _ in range(MAX_REQUESTS):
            if time.time() >= load.stop:
                break
            target = f"{load.path}?speed={rng.uniform(load.lo, load.hi)!r}&{load.query}"
            begin = time.perf_counter()
            try:
                response = http.get(target)
                response.read()
                ok = response.status_code == 200
            except httpx.HTTPError:
                ok = False
            elapsed = time.perf_counter() - begin
            if ok:
                latencies.append(elapsed)
            else:
                errors += 1
        cpu = time.process_time() - cpu
    results.put((latencies, errors, cpu))


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc): the server's cost, whatever else runs."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def busy_seconds() -> float:
    """CPU time the whole machine has spent busy so far, all cores together (Linux /proc/stat: everything but idle
    and I/O wait), so that what other work took during a measurement can be told apart from what it measured."""
    values = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
    return (sum(values) - values[3] - values[4]) / os.sysconf("SC_CLK_TCK")


def run_kind(
    url: str, library: str, interpolate: bool, fmt: str, clients: int, seconds: float, pid: int, lo: float, hi: float
) -> dict:
    query = f"rate=200&periods=2&interpolate={str(interpolate).lower()}" + ("" if fmt == "json" else f"&format={fmt}")
    ctx = mp.get_context("spawn")  # a fresh interpreter per client: nothing inherited from this one
    results: mp.Queue = ctx.Queue()
    start = time.time() + 3.0 + 0.5 * clients  # after every client has started and connected
    load = Load(url, f"/libraries/{library}/reference", query, lo, hi, start, start + seconds)
    procs = [ctx.Process(target=client_process, args=(load, i, results)) for i in range(clients)]
    for p in procs:
        p.start()
    time.sleep(max(0.0, start - time.time()))
    cpu, busy = cpu_seconds(pid), busy_seconds()
    time.sleep(max(0.0, load.stop - time.time()))
    cpu, busy = cpu_seconds(pid) - cpu, busy_seconds() - busy
    out = []
    deadline = time.monotonic() + SETUP_TIMEOUT
    while len(out) < len(procs):
        try:
            out.append(results.get(timeout=1.0))
        except queue.Empty:
            failed = [p for p in procs if p.exitcode not in (None, 0)]
            if failed or time.monotonic() > deadline:
                for p in procs:
                    p.kill()
                missing = len(procs) - len(out)
                raise RuntimeError(f"{missing} of {len(procs)} clients failed or did not finish") from None
    for p in procs:
        p.join(SETUP_TIMEOUT)
    ms = np.concatenate([np.asarray(lat, dtype=float) for lat, _, _ in out]) * 1e3
    errors = sum(e for _, e, _ in out)
    requests = len(ms) + errors
    clients_cpu = sum(c for _, _, c in out)
    kind = f"{library} {'interpolated' if interpolate else 'nearest'}" + ("" if fmt == "json" else f" {fmt}")
    return {
        "kind": kind,
        "requests": requests,
        "rate": requests / seconds,
        "p50": float(np.percentile(ms, 50)) if len(ms) else float("nan"),
        "p99": float(np.percentile(ms, 99)) if len(ms) else float("nan"),
        "max": float(ms.max()) if len(ms) else float("nan"),
        "errors": errors,
        "cpu_ms": 1e3 * cpu / max(1, requests),
        "client_ms": 1e3 * clients_cpu / max(1, requests),
        "ours": (cpu + clients_cpu) / seconds,  # cores the server and the clients kept busy
        "others": max(0.0, busy - cpu - clients_cpu) / seconds,  # cores other work kept busy meanwhile
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--library", default="g1_run", help="library of library/ to ask (default g1_run)")
    p.add_argument("--clients", type=int, default=8, help="client processes (default 8)")
    p.add_argument("--seconds", type=float, default=20.0, help="per request kind (default 20)")
    p.add_argument(
        "--format", default="json", choices=["json", "binary", "both"], help="answer format (default json; both: each)"
    )
    args = p.parse_args()
    formats = ["json", "binary"] if args.format == "both" else [args.format]
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp) / "library"
        directory.mkdir()
        shutil.copy(ROOT / "library" / f"{args.library}.h5", directory)
        port = free_port()
        proc = start_server(directory, port)
        url = f"http://127.0.0.1:{port}"
        try:
            meta = wait_verified(url, args.library)
            lo, hi = meta["speed_min"], meta["speed_max"]
            sample = httpx.get(
                f"{url}/libraries/{args.library}/reference", params={"speed": (lo + hi) / 2}, timeout=SETUP_TIMEOUT
            ).content
            parser = "httptools" if importlib.util.find_spec("httptools") is not None else "h11"
            print(
                f"{args.clients} client processes x {args.seconds:g} s per kind against {url} ({args.library}; rate "
                f"200 Hz, 2 periods, random speeds; one JSON answer {len(sample) / 1e3:.0f} kB; server's HTTP parser "
                f"{parser}; verification "
                f"{meta['verification']['state']})"
            )
            load_before = os.getloadavg()
            rows = [
                run_kind(url, args.library, interp, fmt, args.clients, args.seconds, proc.pid, lo, hi)
                for fmt in formats
                for interp in (False, True)
            ]
            load_after = os.getloadavg()
        finally:
            proc.send_signal(signal.SIGINT)
            proc.wait(30)
    print(
        f"{'reference':<30} {'requests':>9} {'req/s':>7} {'p50 [ms]':>9} {'p99 [ms]':>9} {'max [ms]':>9} "
        f"{'errors':>7} {'server CPU/req [ms]':>20} {'clients CPU/req [ms]':>21} {'cores: ours':>12} {'others':>7}"
    )
    for r in rows:
        print(
            f"{r['kind']:<30} {r['requests']:9d} {r['rate']:7.0f} {r['p50']:9.2f} {r['p99']:9.2f} {r['max']:9.2f} "
            f"{r['errors']:7d} {r['cpu_ms']:20.2f} {r['client_ms']:21.2f} {r['ours']:12.2f} {r['others']:7.2f}"
        )
    print(
        f"machine: {os.cpu_count()} cores, load average (1, 5, 15 min) "
        f"{' '.join(f'{x:.2f}' for x in load_before)} before, {' '.join(f'{x:.2f}' for x in load_after)} after"
    )
    return 1 if any(r["errors"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
