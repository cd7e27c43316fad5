"""Latency of the service's ``/reference`` under concurrent clients, against a live server on loopback.

Starts ``hybridopt serve`` on a copy of the shipped libraries (a free 127.0.0.1 port), then runs CLIENTS threads,
each with its own httpx connection, asking for the reference at a random speed of the library (an interpolated
answer is computed for every request; the nearest gait's is computed once per gait and its speed written into
each answer) for SECONDS, at most MAX_REQUESTS requests per client. Prints p50,
p99 and the largest latency and the error count (any answer but 200, or a failed connection) per request kind,
and the CPU time per request of the server process and of the clients (this process), which share the machine.

    python benchmarks/serve.py [--library g1_run] [--clients 8] [--seconds 20]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MAX_REQUESTS = 100_000  # per client: the loop is bounded in count as well as in time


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


def client_loop(url: str, params: dict, lo: float, hi: float, stop: float, seed: int, out: list, errors: list) -> None:
    rng = random.Random(seed)
    with httpx.Client(base_url=url, timeout=10) as http:
        for _ in range(MAX_REQUESTS):
            if time.monotonic() >= stop:
                return
            query = {**params, "speed": rng.uniform(lo, hi)}
            start = time.perf_counter()
            try:
                response = http.get(params["path"], params={k: v for k, v in query.items() if k != "path"})
                response.read()
                ok = response.status_code == 200
            except httpx.HTTPError:
                ok = False
            elapsed = time.perf_counter() - start
            (out if ok else errors).append(elapsed)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc): the server's cost, whatever else runs."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_kind(url: str, library: str, interpolate: bool, clients: int, seconds: float, pid: int) -> dict:
    meta = httpx.get(f"{url}/libraries/{library}").json()
    lo, hi = meta["speed_min"], meta["speed_max"]
    params = {
        "path": f"/libraries/{library}/reference",
        "rate": 200,
        "periods": 2,
        "interpolate": str(interpolate).lower(),
    }
    latencies: list[float] = []
    errors: list[float] = []
    cpu, own = cpu_seconds(pid), time.process_time()
    stop = time.monotonic() + seconds
    threads = [
        threading.Thread(target=client_loop, args=(url, params, lo, hi, stop, i, latencies, errors))
        for i in range(clients)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    cpu, own = cpu_seconds(pid) - cpu, time.process_time() - own
    ms = np.array(latencies) * 1e3
    return {
        "kind": f"{library} {'interpolated' if interpolate else 'nearest'}",
        "requests": len(latencies) + len(errors),
        "rate": (len(latencies) + len(errors)) / seconds,
        "p50": float(np.percentile(ms, 50)) if len(ms) else float("nan"),
        "p99": float(np.percentile(ms, 99)) if len(ms) else float("nan"),
        "max": float(ms.max()) if len(ms) else float("nan"),
        "errors": len(errors),
        "cpu_ms": 1e3 * cpu / max(1, len(latencies) + len(errors)),
        "client_ms": 1e3 * own / max(1, len(latencies) + len(errors)),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--library", default="g1_run", help="library of library/ to ask (default g1_run)")
    p.add_argument("--clients", type=int, default=8)
    p.add_argument("--seconds", type=float, default=20.0, help="per request kind (default 20)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp) / "library"
        directory.mkdir()
        shutil.copy(ROOT / "library" / f"{args.library}.h5", directory)
        port = free_port()
        proc = start_server(directory, port)
        url = f"http://127.0.0.1:{port}"
        try:
            meta = httpx.get(f"{url}/libraries/{args.library}").json()
            middle = (meta["speed_min"] + meta["speed_max"]) / 2
            sample = httpx.get(f"{url}/libraries/{args.library}/reference", params={"speed": middle}).content
            print(
                f"{args.clients} clients x {args.seconds:g} s per kind against {url} ({args.library}; rate 200 Hz, "
                f"2 periods, random speeds; one answer {len(sample) / 1e3:.0f} kB)"
            )
            rows = [
                run_kind(url, args.library, interp, args.clients, args.seconds, proc.pid) for interp in (False, True)
            ]
        finally:
            proc.send_signal(signal.SIGINT)
            proc.wait(30)
    print(
        f"{'reference':<26} {'requests':>9} {'req/s':>7} {'p50 [ms]':>9} {'p99 [ms]':>9} {'max [ms]':>9} "
        f"{'errors':>7} {'server CPU/req [ms]':>20} {'clients CPU/req [ms]':>21}"
    )
    for r in rows:
        print(
            f"{r['kind']:<26} {r['requests']:9d} {r['rate']:7.0f} {r['p50']:9.2f} {r['p99']:9.2f} {r['max']:9.2f} "
            f"{r['errors']:7d} {r['cpu_ms']:20.2f} {r['client_ms']:21.2f}"
        )
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at the end")
    return 1 if any(r["errors"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
