"""``hybridopt verify`` of a library file, run as its own process, and its table read back as a summary.

A separate process keeps Pinocchio and MuJoCo out of the server, lets a job's verification be stopped like its
solve, and checks exactly what the command a user would run checks.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

_SUMMARY = re.compile(r"^(\d+)/(\d+) gaits pass")


def verify_command(path: Path, robot_file: Path | None) -> list[str]:
    command = [sys.executable, "-m", "hybridopt.cli", "verify", str(path)]
    return [*command, "--robot", str(robot_file)] if robot_file is not None else command


def parse_verify_output(stdout: str, returncode: int, stderr: str = "") -> dict[str, Any]:
    """The summary of ``hybridopt verify``'s output: state (passed, failed or error), the counts, and for each
    failing gait its failed checks."""
    lines = stdout.splitlines()
    failures = []
    for line in lines[1:]:
        if "  FAIL: " in line:
            gait, _, reasons = line.partition("  FAIL: ")
            failures.append({"gait": gait.split()[0], "checks": [r.strip() for r in reasons.split(";") if r.strip()]})
    counts = next((m for m in map(_SUMMARY.match, reversed(lines)) if m), None)
    if counts is None or returncode not in (0, 1):
        detail = (stderr.strip().splitlines() or ["verify gave no summary"])[-1]
        return {"state": "error", "passed": 0, "total": 0, "failures": [], "error": detail}
    passed, total = int(counts[1]), int(counts[2])
    state = "passed" if returncode == 0 and passed == total else "failed"
    return {"state": state, "passed": passed, "total": total, "failures": failures}


def run_verify(path: Path, robot_file: Path | None = None, timeout: float = 600.0) -> dict[str, Any]:
    """Verify one library now (blocking) and summarize."""
    try:
        done = subprocess.run(
            verify_command(path, robot_file), capture_output=True, text=True, timeout=timeout, check=False
        )
    except subprocess.TimeoutExpired:
        return {"state": "error", "passed": 0, "total": 0, "failures": [], "error": f"verify ran over {timeout} s"}
    return parse_verify_output(done.stdout, done.returncode, done.stderr)
