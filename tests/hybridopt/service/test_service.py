"""``hybridopt serve`` against a live server process on loopback: every endpoint, bad input, jobs (published,
failed, cancelled, interrupted by a dead server), the client, train.py's served library, and the page in Chromium.

The served directory is a temporary copy of the shipped libraries; jobs solve RABBIT walking gaits (seconds), and a
job that must still be running when it is stopped or its server killed solves the G1 library (minutes).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from hybridopt.cli import main
from hybridopt.client import LibraryClient, LibraryClientError, is_url
from hybridopt.gaitlib import GaitLibrary
from hybridopt.service.problems import MAX_YAML_BYTES
from tests import ROOT

TOKEN = "s3cret-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
LIBRARIES = ("rabbit_walk", "rabbit_run", "g1_run")
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``hybridopt serve DIR`` in its own process on a free loopback port."""

    def __init__(self, directory: Path, *extra: str) -> None:
        self.directory = directory
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = open(directory.parent / f"server-{self.port}.log", "w")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hybridopt.cli", "serve", str(directory), "--port", str(self.port), *extra],
            cwd=ROOT,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        self.http = httpx.Client(base_url=self.url, timeout=60)
        deadline = time.monotonic() + 60
        while True:
            assert self.proc.poll() is None, (directory.parent / f"server-{self.port}.log").read_text()
            with contextlib.suppress(httpx.HTTPError):
                if self.http.get("/health").status_code == 200:
                    break
            assert time.monotonic() < deadline, "the server did not answer /health"
            time.sleep(0.2)

    def stop(self, sig: int = signal.SIGINT) -> int:
        self.http.close()
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        rc = self.proc.wait(60)
        self.log.close()
        return rc


def wait_job(http: httpx.Client, job_id: str, states: tuple[str, ...], timeout: float = 120.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        job = http.get(f"/jobs/{job_id}").json()
        if job["state"] in states:
            return job
        assert time.monotonic() < deadline, f"job {job_id} still {job['state']}"
        time.sleep(0.2)


def solve_processes(server_pid: int) -> list[int]:
    """Processes of job solves started by the server ``server_pid`` (its children running solve_job)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        with contextlib.suppress(OSError):
            cmd = (entry / "cmdline").read_bytes().split(b"\0")
            if (
                b"hybridopt.service.solve_job" in cmd
                and cmd[cmd.index(b"hybridopt.service.solve_job") + 1] == str(server_pid).encode()
            ):
                found.append(int(entry.name))
    return found


@pytest.fixture(scope="module")
def served(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("service") / "library"
    directory.mkdir()
    for name in LIBRARIES:
        shutil.copy(ROOT / "library" / f"{name}.h5", directory)
    return directory


@pytest.fixture(scope="module")
def server(served: Path) -> Iterator[Server]:
    s = Server(served, "--token", TOKEN, "--max-queued", "1", "--workers", "1")
    yield s
    assert s.stop() in (0, 130)


@pytest.fixture(scope="module")
def http(server: Server) -> httpx.Client:
    return server.http


# ------------------------------------------------------------------------------------------------ libraries
def test_health_and_docs(http):
    assert http.get("/health").json()["status"] == "ok"
    assert "/libraries/{lib}/reference" in http.get("/openapi.json").json()["paths"]
    docs = http.get("/docs")
    assert docs.status_code == 200 and "/static/vendor/swagger-ui/swagger-ui-bundle.js" in docs.text
    assert http.get("/static/vendor/swagger-ui/swagger-ui-bundle.js").status_code == 200


def test_libraries_list_robot_count_range_sha_and_verification(http, served):
    deadline = time.monotonic() + 120
    while True:
        libs = {lib["name"]: lib for lib in http.get("/libraries").json()}
        if all(lib["verification"]["state"] != "pending" for lib in libs.values()) or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    assert set(LIBRARIES) <= set(libs)
    for name in LIBRARIES:
        path = served / f"{name}.h5"
        lib = GaitLibrary.open(path)
        row = libs[name]
        assert row["robot"] == lib.header.robot and row["gaits"] == len(lib)
        assert (row["speed_min"], row["speed_max"]) == (lib.speeds[0], lib.speeds[-1])
        assert row["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
        assert row["verification"]["state"] == "passed", row["verification"]
        assert row["verification"]["passed"] == row["verification"]["total"] == len(lib) + (lib.standing is not None)


def test_metadata_is_the_header(http, served):
    meta = http.get("/libraries/g1_run").json()
    lib = GaitLibrary.open(served / "g1_run.h5")
    assert meta["joint_names"] == list(lib.header.joint_names)
    assert [o["name"] for o in meta["outputs"]] == list(lib.header.output_names)
    assert [o["kind"] for o in meta["outputs"]] == list(lib.header.output_kinds)
    assert meta["domains"] == lib.gait(lib.names[0]).domains
    assert meta["q_convention"] == lib.header.q_convention
    assert [g["name"] for g in meta["gait_list"]] == lib.names
    assert len(meta["effort_limit"]) == len(lib.header.joint_names) and min(meta["effort_limit"]) > 0


# ------------------------------------------------------------------------------------------------ reference
def _expected_reference(lib: GaitLibrary, speed: float, rate: float, periods: float, interpolate: bool) -> dict:
    """The reference from the reader API alone, for a one-domain library (node time = phase × duration)."""
    gait = lib.interpolate(speed) if interpolate else lib.nearest(speed)
    T = gait.step_duration
    n = int(np.ceil(periods * T * rate - 1e-9))
    t = np.arange(n) / rate
    phase = np.clip(t / T - np.floor(t / T + 1e-12), 0, 1)
    y, ydot = gait.desired(phase)
    speeds = lib.speeds
    if interpolate:
        i = int(np.clip(np.searchsorted(speeds, speed, side="right") - 1, 0, len(speeds) - 2))
        pairs = [(lib.gait(lib.names[i]), None), (lib.gait(lib.names[i + 1]), None)]
        w = (speed - speeds[i]) / (speeds[i + 1] - speeds[i])
        weights = [1 - w, w]
    else:
        pairs, weights = [(gait, None)], [1.0]
    q = sum(wk * np.stack([np.interp(phase * g.step_duration, g.t, col) for col in g.q.T], 1)
            for wk, (g, _) in zip(weights, pairs, strict=True))  # fmt: skip
    tau = sum(wk * np.stack([np.interp(phase * g.step_duration, g.t, col) for col in g.tau.T], 1)
              for wk, (g, _) in zip(weights, pairs, strict=True))  # fmt: skip
    return {"t": t, "outputs": y, "outputs_dot": ydot, "q": q, "tau": tau, "domain": gait.domain_at(phase)}


@pytest.mark.parametrize("interpolate", [False, True])
def test_reference_equals_the_reader_api(http, served, interpolate):
    lib = GaitLibrary.open(served / "rabbit_walk.h5")
    params = {"speed": 0.5123, "rate": 200, "periods": 2, "interpolate": str(interpolate).lower()}
    ref = http.get("/libraries/rabbit_walk/reference", params=params).json()
    expected = _expected_reference(lib, 0.5123, 200, 2, interpolate)
    for key, value in expected.items():
        np.testing.assert_allclose(np.asarray(ref[key]), value, rtol=0, atol=1e-12, err_msg=key)
    assert ref["interpolated"] is interpolate and ref["speed"] == 0.5123
    assert ref["gaits"] == (["v0_450", "v0_550"] if interpolate else ["v0_550"])
    assert np.asarray(ref["contact"])[:, 0].all() and not np.asarray(ref["contact"])[:, 1].any()  # left stance


def test_a_long_reference_is_streamed_and_still_exact(http, served):
    lib = GaitLibrary.open(served / "rabbit_walk.h5")
    params = {"speed": 0.7, "rate": 2000, "periods": 10, "interpolate": "true"}
    with http.stream("GET", "/libraries/rabbit_walk/reference", params=params) as response:
        chunks = list(response.iter_raw())
    assert response.status_code == 200 and len(chunks) > 1
    ref = json.loads(b"".join(chunks))
    expected = _expected_reference(lib, 0.7, 2000, 10, True)
    assert len(ref["t"]) == len(expected["t"]) > 7000
    np.testing.assert_allclose(np.asarray(ref["outputs"]), expected["outputs"], rtol=0, atol=1e-12)


def test_reference_of_a_running_library_has_flight(http, served):
    lib = GaitLibrary.open(served / "rabbit_run.h5")
    ref = http.get("/libraries/rabbit_run/reference", params={"speed": 1.5, "interpolate": "true"}).json()
    y, _ = lib.interpolate(1.5).desired(np.asarray(ref["phase"]))
    again = http.get("/libraries/rabbit_run/reference", params={"speed": 1.31}).json()  # nearest, 1.4's answer
    assert again["speed"] == 1.31 and again["gait"] == lib.nearest(1.31).name
    cached = http.get("/libraries/rabbit_run/reference", params={"speed": 1.33}).json()
    assert cached["speed"] == 1.33 and {**cached, "speed": 1.31} == again
    np.testing.assert_allclose(np.asarray(ref["outputs"]), y, rtol=0, atol=1e-12)
    contact, force = np.asarray(ref["contact"]), np.asarray(ref["contact_force"])
    assert (~contact.any(1)).any(), "no flight phase"
    assert np.all(force[~contact] == 0) and np.all(force[contact][:, 2] > 0)


def _expected_nodes(lib: GaitLibrary, speed: float, phase: np.ndarray, interpolate: bool, key: str) -> np.ndarray:
    """A node array at step phases from the reader API and np.interp alone, for any number of domains: each stored
    gait taken at the same domain and domain phase as the (interpolated or nearest) gait, then blended."""
    gait = lib.interpolate(speed) if interpolate else lib.nearest(speed)
    domain, s = gait.domain_phase(phase)
    if interpolate:
        i = int(np.clip(np.searchsorted(lib.speeds, speed, side="right") - 1, 0, len(lib) - 2))
        w = (speed - lib.speeds[i]) / (lib.speeds[i + 1] - lib.speeds[i])
        parts = [(1 - w, lib.gait(lib.names[i])), (w, lib.gait(lib.names[i + 1]))]
    else:
        parts = [(1.0, gait)]
    total = 0.0
    for weight, g in parts:
        dd = np.asarray(g.domain_durations)
        t = np.concatenate([[0.0], np.cumsum(dd)[:-1]])[domain] + s * dd[domain]
        values = np.asarray(getattr(g, key)).reshape(len(g.t), -1)
        sampled = np.stack([np.interp(t, g.t, col) for col in values.T], 1)
        total = total + weight * sampled.reshape((len(t), *np.shape(getattr(g, key))[1:]))
    return total


@pytest.mark.parametrize("name", ["rabbit_run", "g1_run"])
@pytest.mark.parametrize("interpolate", [False, True])
def test_reference_of_two_domains_equals_the_reader_api(http, served, name, interpolate):
    lib = GaitLibrary.open(served / f"{name}.h5")
    speed = float(np.mean(lib.speeds[:2])) + 0.013
    params = {"speed": speed, "rate": 300, "periods": 1.5, "interpolate": str(interpolate).lower()}
    ref = http.get(f"/libraries/{name}/reference", params=params).json()
    gait = lib.interpolate(speed) if interpolate else lib.nearest(speed)
    phase = np.asarray(ref["phase"])
    assert len(set(ref["domain"])) == 2
    np.testing.assert_array_equal(ref["domain"], gait.domain_at(phase))
    for got, expected in zip((ref["outputs"], ref["outputs_dot"]), gait.desired(phase), strict=True):
        np.testing.assert_allclose(np.asarray(got), expected, rtol=0, atol=1e-12)
    for key in ("q", "v", "tau"):
        expected = _expected_nodes(lib, speed, phase, interpolate, key)
        np.testing.assert_allclose(np.asarray(ref[key]), expected, rtol=0, atol=1e-12, err_msg=key)
    wrench = _expected_nodes(lib, speed, phase, interpolate, "contact_wrench")
    np.testing.assert_allclose(np.asarray(ref["contact_force"]), wrench[..., :3], rtol=0, atol=1e-12)


@pytest.mark.parametrize("interpolate", [False, True])
def test_binary_reference_is_the_json_one(http, interpolate):
    from hybridopt.client import read_binary_reference

    params = {"speed": 1.37, "rate": 250, "periods": 3, "interpolate": str(interpolate).lower()}
    as_json = http.get("/libraries/rabbit_run/reference", params=params)
    as_binary = http.get("/libraries/rabbit_run/reference", params={**params, "format": "binary"})
    assert as_binary.status_code == 200 and as_binary.headers["content-type"] == "application/octet-stream"
    assert len(as_binary.content) < len(as_json.content) / 2
    expected, got = as_json.json(), read_binary_reference(as_binary.content)
    assert got.keys() == expected.keys() and got["speed"] == 1.37
    for key, value in expected.items():
        if isinstance(got[key], np.ndarray):  # the same numbers bit for bit, and the same kinds (bool, int, float)
            assert got[key].dtype == np.asarray(value).dtype, key
            np.testing.assert_array_equal(got[key], np.asarray(value), err_msg=key)
        else:
            assert got[key] == value, key
    got["q"][0, 0] += 1.0  # the arrays are the caller's to change


def test_a_kept_answer_is_a_fresh_one(http, served):
    from hybridopt.service.references import sample_reference

    lib = GaitLibrary.open(served / "g1_run.h5")
    params = {"speed": 2.0123456789, "rate": 200, "periods": 2, "interpolate": "true"}
    first = http.get("/libraries/g1_run/reference", params=params)
    again = http.get("/libraries/g1_run/reference", params=params)  # kept from the first
    assert again.content == first.content
    fresh = sample_reference(lib, 2.0123456789, rate=200, periods=2, interpolate=True)
    answer = again.json()
    for key, value in fresh.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(np.asarray(answer[key]), value, err_msg=key)
        else:
            assert answer[key] == value, key
    nearby = http.get("/libraries/g1_run/reference", params={**params, "speed": 2.0123456788}).json()
    assert nearby["speed"] == 2.0123456788 and nearby["outputs"] != answer["outputs"]  # exact speeds, never rounded


def test_answer_cache_is_bounded_in_bytes():
    from hybridopt.service.app import AnswerCache

    cache = AnswerCache(100)
    cache.put(("a",), b"x" * 40, 40)
    cache.put(("b",), b"y" * 40, 40)
    assert cache.get(("a",)) == b"x" * 40  # a is now the most recently used
    cache.put(("c",), b"z" * 40, 40)
    assert cache.get(("b",)) is None and cache.get(("a",)) is not None and cache.size == 80 and len(cache) == 2
    cache.put(("d",), b"w" * 101, 101)  # larger than the whole bound: not kept, nothing dropped for it
    assert cache.get(("d",)) is None and len(cache) == 2
    cache.put(("a",), b"v" * 10, 10)  # replaced: its old size no longer counts
    assert cache.size == 50 and cache.get(("a",)) == b"v" * 10


# ------------------------------------------------------------------------------------------------ gaits
def test_gait_as_json_npz_h5_and_robot_rl(http, served):
    lib = GaitLibrary.open(served / "rabbit_walk.h5")
    g = lib.gait("v0_450")
    as_json = http.get("/libraries/rabbit_walk/gaits/v0_450").json()
    for key in ("t", "q", "v", "tau", "contact_wrench", "outputs", "bezier"):
        np.testing.assert_array_equal(np.asarray(as_json[key]), getattr(g, key), err_msg=key)
    npz = np.load(io.BytesIO(http.get("/libraries/rabbit_walk/gaits/v0_450", params={"format": "npz"}).content))
    for key in ("t", "domain_index", "q", "v", "a", "tau", "contact_wrench", "contact_point", "outputs"):
        np.testing.assert_array_equal(npz[key], getattr(g, key), err_msg=key)
    assert list(npz["contact_names"]) == g.contact_names
    response = http.get("/libraries/rabbit_walk/gaits/v0_450", params={"format": "h5"})
    one = served.parent / "one.h5"
    one.write_bytes(response.content)
    single = GaitLibrary.open(one)
    assert single.names == ["v0_450"]
    np.testing.assert_array_equal(single.gait("v0_450").q, g.q)
    zipped = zipfile.ZipFile(io.BytesIO(http.get("/libraries/rabbit_walk/gaits/v0_450?format=robot_rl").content))
    assert zipped.namelist() == ["rabbit_walk_v0_450.yaml"]


def test_library_download_has_the_listed_sha256(http, served):
    sha = next(lib["sha256"] for lib in http.get("/libraries").json() if lib["name"] == "rabbit_run")
    response = http.get("/libraries/rabbit_run/library.h5")
    assert hashlib.sha256(response.content).hexdigest() == sha == response.headers["x-content-sha256"]
    assert http.get("/libraries/rabbit_run/library.h5", headers={"If-None-Match": f'"{sha}"'}).status_code == 304


def test_plots_and_view(http):
    for params in ({}, {"kind": "library"}):
        response = http.get("/libraries/rabbit_walk/gaits/v0_450/plot.png", params=params)
        assert response.status_code == 200 and response.content.startswith(b"\x89PNG")
    view = http.get("/libraries/rabbit_walk/gaits/v0_450/view")
    assert view.status_code == 200 and "MeshCat" in view.text
    assert http.get("/").status_code == 200 and "gait libraries" in http.get("/").text


# ------------------------------------------------------------------------------------------------ bad input
def test_bad_requests_are_named_4xx(http):
    response = http.get("/libraries/nope")
    assert response.status_code == 404 and "rabbit_walk" in response.json()["detail"]
    response = http.get("/libraries/rabbit_walk/reference", params={"speed": 3.0})
    assert response.status_code == 400 and "outside the library's range" in response.json()["detail"]
    response = http.get("/libraries/rabbit_walk/reference", params={"speed": 0.5, "rate": 2000, "periods": 100})
    assert response.status_code == 400 and "samples asked" in response.json()["detail"]
    assert http.get("/libraries/rabbit_walk/reference", params={"speed": "nan"}).status_code in (400, 422)
    for bad, name in (({"format": "xml"}, "format"), ({"rate": -1}, "rate"), ({"interpolate": "maybe"}, "interpolate")):
        response = http.get("/libraries/rabbit_walk/reference", params={"speed": 0.5, **bad})
        assert response.status_code == 400 and response.json()["detail"].startswith(f"{name}: "), bad
    response = http.get("/libraries/rabbit_walk/reference", params={"speed": 3.0, "format": "binary"})
    assert response.status_code == 400 and "outside the library's range" in response.json()["detail"]
    assert http.get("/libraries/rabbit_walk/gaits/v9_999").status_code == 404
    for path in ("/libraries/..%2F..%2Fetc%2Fpasswd", "/libraries/rabbit_walk/gaits/..%2F..%2Fg1_run"):
        assert http.get(path).status_code in (400, 404), path
    assert http.get("/jobs/nope").status_code == 404
    for bad in ("periods", "rate"):
        response = http.get("/libraries/rabbit_walk/reference", params={"speed": 0.5, bad: "nan"})
        assert response.status_code == 400 and response.json()["detail"] == f"{bad}: Input should be a finite number"
    unknown = http.delete("/jobs/deadbeef0000", headers=AUTH)
    assert unknown.status_code == 404 and unknown.json()["detail"] == "no job 'deadbeef0000'"


def test_speeds_no_gait_can_have_are_refused_as_json(http):
    """NaN and 1e400 (infinite) have no JSON form, so the 422 does not quote them back; 1e308 is a number but no
    speed a legged robot runs at."""
    for raw in (b"[NaN]", b"[1e400]"):
        body = b'{"problem": "rabbit/walk", "speeds": ' + raw + b"}"
        response = http.post("/jobs", content=body, headers={**AUTH, "Content-Type": "application/json"})
        assert response.status_code == 422, response.text
        assert response.json()["detail"][0]["loc"] == ["body", "speeds", "0"]
    response = _post(http, {"problem": "rabbit/walk", "speeds": [1e308, 5.0]})
    assert response.status_code == 400 and "at most 40 m/s" in response.json()["detail"]


def _post(http, body: dict, auth: bool = True) -> httpx.Response:
    return http.post("/jobs", json=body, headers=AUTH if auth else {})


def test_writes_need_the_token(http):
    assert _post(http, {"problem": "rabbit/walk"}, auth=False).status_code == 401
    wrong = http.post("/jobs", json={"problem": "rabbit/walk"}, headers={"Authorization": "Bearer wrong"})
    assert wrong.status_code == 401
    assert http.delete("/jobs/whatever").status_code == 401
    malformed = http.post("/jobs", content=b"{bad", headers={"Content-Type": "application/json"})
    assert malformed.status_code == 401  # refused from its headers: a body that may not write is not parsed


def _chunks(total: int, size: int = 16384) -> Iterator[bytes]:
    """A request body sent in chunks, without a Content-Length to refuse it by."""
    yield b'{"problem": "'
    for _ in range(total // size):
        yield b"x" * size
    yield b'"}'


def test_a_body_over_the_limit_is_refused_however_it_is_sent(http):
    announced = http.post("/jobs", content=b"x" * (3 * MAX_YAML_BYTES), headers=AUTH)
    assert announced.status_code == 413
    chunked = http.post("/jobs", content=_chunks(50 * 2**20), headers={**AUTH, "Content-Type": "application/json"})
    assert chunked.status_code == 413 and "at most" in chunked.json()["detail"]
    unauthorized = http.post("/jobs", content=_chunks(50 * 2**20), headers={"Content-Type": "application/json"})
    assert unauthorized.status_code == 401
    small = http.post("/jobs", content=_chunks(1000), headers={**AUTH, "Content-Type": "application/json"})
    assert small.status_code == 400 and "neither a problem name" in small.json()["detail"]  # read whole, then checked


def test_bad_problems_are_refused_with_named_errors(http):
    walk = (ROOT / "robots" / "rabbit" / "walk.yaml").read_text()
    cases = [
        ({"problem": "../../etc/passwd"}, 400, "neither a problem name"),
        ({"problem": "rabbit/nope"}, 400, "no file robots/rabbit/nope.yaml"),
        ({"problem": "name: x\nrobot: [unclosed\n"}, 400, "not valid YAML"),
        ({"problem": walk.replace("robot: robot.yaml", "robot: ../g1/robot.yaml"), "robot": "rabbit"}, 400, "'robot'"),
        ({"problem": walk.replace("robot: robot.yaml", "robot: /etc/passwd"), "robot": "rabbit"}, 400, "'robot'"),
        ({"problem": walk, "robot": "../rabbit"}, 400, "not a path"),
        ({"problem": walk.replace("costs:", "costz:"), "robot": "rabbit"}, 400, "costz"),
        ({"problem": "rabbit/walk", "speeds": [0.45, 0.45]}, 400, "distinct"),
        ({"problem": "rabbit/walk", "name": "../evil"}, 400, "not a path"),
        ({"problem": "rabbit/walk", "start_from": "nope"}, 404, "no library"),
        ({"problem": "x: " + "y" * MAX_YAML_BYTES}, 413, "at most"),
    ]
    for body, status, words in cases:
        response = _post(http, body)
        assert response.status_code == status, (body.get("problem", "")[:40], response.text)
        assert words in json.dumps(response.json()["detail"]), (words, response.text)


# ------------------------------------------------------------------------------------------------ jobs
def test_job_solves_verifies_and_publishes(http, served):
    body = {"problem": "rabbit/walk", "speeds": [0.45, 0.55], "name": "rabbit_job", "start_from": "rabbit_walk"}
    job = _post(http, body)
    assert job.status_code == 202
    job_id = job.json()["id"]
    events, rows = [], []
    with http.stream("GET", f"/jobs/{job_id}/events", timeout=120) as stream:
        kind = None
        for line in stream.iter_lines():
            if line.startswith("event: "):
                kind = line[7:]
                events.append(kind)
            elif line.startswith("data: ") and kind == "row":
                rows.append(json.loads(line[6:]))
            if kind == "end":
                break
    final = http.get(f"/jobs/{job_id}").json()
    assert final["state"] == "succeeded", final
    assert [r["speed"] for r in rows] == [0.45, 0.55] and all(r["status"] == "Solve_Succeeded" for r in rows)
    assert final["rows"] == rows and "state" in events
    published = GaitLibrary.open(served / "rabbit_job.h5")
    assert published.names == ["v0_450", "v0_550"]
    listed = next(lib for lib in http.get("/libraries").json() if lib["name"] == "rabbit_job")
    assert listed["verification"]["state"] == "passed"
    assert not any((served / ".jobs").iterdir())


def test_failed_job_publishes_nothing_and_names_the_constraints(http, served):
    walk = (ROOT / "robots" / "rabbit" / "walk.yaml").read_text()
    text = walk.replace("ipopt: {mu_init: 1.0e-4}", "ipopt: {mu_init: 1.0e-4, max_iter: 3}")
    job_id = _post(http, {"problem": text, "robot": "rabbit", "speeds": [0.45], "name": "rabbit_fail"}).json()["id"]
    job = wait_job(http, job_id, ("succeeded", "failed"))
    assert job["state"] == "failed" and "did not converge" in job["error"]
    assert job["failures"] and all(f["constraint"] and f["violation"] > 0 for f in job["failures"])
    assert job["rows"][0]["status"] == "Maximum_Iterations_Exceeded"
    assert not (served / "rabbit_fail.h5").exists() and not any((served / ".jobs").iterdir())


def test_a_job_that_cannot_merge_says_so_in_the_apis_terms(http, served):
    """Gaits of another problem cannot join a library: the job fails with the reason, the library is untouched,
    and the error shows neither the server's paths nor the command line's flags."""
    before = (served / "rabbit_run.h5").read_bytes()
    job_id = _post(http, {"problem": "rabbit/walk", "speeds": [0.45], "name": "rabbit_run"}).json()["id"]
    job = wait_job(http, job_id, ("succeeded", "failed"))
    assert job["state"] == "failed" and "cannot merge" in job["error"], job["error"]
    assert str(served) not in job["error"] and "--replace" not in job["error"] and "'name'" in job["error"]
    assert (served / "rabbit_run.h5").read_bytes() == before


def test_queue_limit_and_a_job_cancelled_midway(http, server, served):
    """The server takes one running and one queued job (429 beyond); a G1 solve stopped while it runs publishes
    nothing and leaves no process behind."""
    running = _post(http, {"problem": "g1/run", "name": "g1_job"}).json()["id"]
    wait_job(http, running, ("running",), timeout=60)
    queued = _post(http, {"problem": "g1/run", "name": "g1_job2"}).json()["id"]
    third = _post(http, {"problem": "g1/run", "name": "g1_job3"})
    assert third.status_code == 429 and "queued" in third.json()["detail"]
    assert http.delete(f"/jobs/{queued}", headers=AUTH).json()["state"] == "cancelled"
    time.sleep(2.0)  # into the solve: its cluster is up and building
    assert solve_processes(server.proc.pid)
    http.delete(f"/jobs/{running}", headers=AUTH)
    job = wait_job(http, running, ("cancelled", "failed", "succeeded"), timeout=60)
    assert job["state"] == "cancelled" and job["published"] is None
    assert not (served / "g1_job.h5").exists() and not (served / "g1_job2.h5").exists()
    assert not any((served / ".jobs").iterdir())
    assert not solve_processes(server.proc.pid)


def test_restart_reports_a_running_job_as_interrupted(tmp_path):
    directory = tmp_path / "library"
    directory.mkdir()
    shutil.copy(ROOT / "library" / "rabbit_walk.h5", directory)
    first = Server(directory, "--workers", "1")
    job_id = first.http.post("/jobs", json={"problem": "g1/run", "name": "g1_job"}).json()["id"]
    wait_job(first.http, job_id, ("running",), timeout=60)
    time.sleep(1.0)
    pid = first.proc.pid
    assert first.stop(signal.SIGKILL) == -signal.SIGKILL
    deadline = time.monotonic() + 30
    while solve_processes(pid):  # the solve dies with its server
        assert time.monotonic() < deadline, "a job's process outlived its killed server"
        time.sleep(0.2)
    second = Server(directory)
    try:
        job = second.http.get(f"/jobs/{job_id}").json()
        assert job["state"] == "interrupted" and job["published"] is None
        assert not (directory / "g1_job.h5").exists() and not (directory / ".jobs").exists()
    finally:
        second.stop()


def test_what_the_listing_leaves_out_is_not_served_and_damage_names_no_path(tmp_path):
    """A folder named like a library and a link to a file outside are not served (404, as the listing leaves them
    out); a damaged library is the server's error (500), named by the library, the server's paths kept to itself."""
    directory = tmp_path / "library"
    directory.mkdir()
    shutil.copy(ROOT / "library" / "rabbit_walk.h5", directory)
    shutil.copy(ROOT / "library" / "rabbit_run.h5", tmp_path / "outside.h5")
    (directory / "folder.h5").mkdir()
    (directory / "linked.h5").symlink_to(tmp_path / "outside.h5")
    (directory / "damaged.h5").write_bytes((ROOT / "library" / "rabbit_walk.h5").read_bytes()[:20000])
    server = Server(directory)
    try:
        for name in ("folder", "linked"):
            for path in (f"/libraries/{name}", f"/libraries/{name}/library.h5"):
                response = server.http.get(path)
                assert response.status_code == 404 and "rabbit_walk" in response.json()["detail"], path
        damaged = server.http.get("/libraries/damaged")
        assert damaged.status_code == 500 and "library 'damaged' cannot be read" in damaged.json()["detail"]
        assert str(tmp_path) not in damaged.text
        listing = server.http.get("/libraries")
        assert listing.status_code == 200 and str(tmp_path) not in listing.text
        by_name = {row["name"]: row for row in listing.json()}
        assert sorted(by_name) == ["damaged", "rabbit_walk"] and "error" in by_name["damaged"]
    finally:
        server.stop()


def test_a_port_beyond_65535_is_named(served, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["serve", str(served), "--port", "70000"])
    assert exit_.value.code == 2 and "expected a port from 1 to 65535, got 70000" in capsys.readouterr().err


def test_off_loopback_needs_a_token(served, capsys):
    assert main(["serve", str(served), "--host", "0.0.0.0", "--port", str(_free_port())]) == 2
    assert "--token" in capsys.readouterr().err


def test_a_directory_is_served_once(server, served):
    """A second server of the directory would take the first one's running jobs for a dead server's leftovers."""
    done = subprocess.run(
        [sys.executable, "-m", "hybridopt.cli", "serve", str(served), "--port", str(_free_port())],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 2 and "is served already" in done.stderr


# ------------------------------------------------------------------------------------------------ client
def test_client_has_the_reader_api(server, served, tmp_path):
    lib = GaitLibrary.open(served / "rabbit_walk.h5")
    with LibraryClient(f"{server.url}/libraries/rabbit_walk", cache_dir=tmp_path) as client:
        np.testing.assert_array_equal(client.speeds, lib.speeds)
        assert client.names == lib.names
        near = client.nearest(0.52)
        assert near.name == lib.nearest(0.52).name
        np.testing.assert_array_equal(near.q, lib.nearest(0.52).q)
        phase = np.linspace(0, 1, 17)
        for a, b in zip(client.interpolate(0.52).desired(phase), lib.interpolate(0.52).desired(phase), strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        ref = client.reference(0.52, rate=100, periods=1, interpolate=True)
        np.testing.assert_allclose(ref["outputs"], lib.interpolate(0.52).desired(ref["phase"])[0], atol=1e-12)
        path = client.fetch()
        assert path.name == f"{client.sha256}.h5" and GaitLibrary.open(path).names == lib.names
        assert client.fetch() == path  # cached
        with pytest.raises(ValueError, match="outside"):
            client.interpolate(5.0)
        with pytest.raises(LibraryClientError, match=r"no gait '\.\./\.\./\.\./health'"):
            client.gait("../../../health")
    for not_a_library in (server.url, f"{server.url}/libraries"):
        with pytest.raises(LibraryClientError, match="not a served gait library"):
            LibraryClient(not_a_library, cache_dir=tmp_path)


def test_train_reads_a_served_library(server, monkeypatch, tmp_path):
    from rl_consumer.train import parse_args

    monkeypatch.setattr("hybridopt.client.DEFAULT_CACHE", tmp_path / "libraries")
    url = f"{server.url}/libraries/g1_run"
    assert is_url(url)
    args = parse_args(["--library", url, "--iterations", "1"])
    sha = hashlib.sha256((ROOT / "library" / "g1_run.h5").read_bytes()).hexdigest()
    assert Path(args.library) == tmp_path / "libraries" / f"{sha}.h5"


# ------------------------------------------------------------------------------------------------ the page
def test_page_in_chromium(server, served, tmp_path):
    """The page lists the libraries, redraws the plots when the slider moves, and follows a RABBIT job to its
    end; the screenshot goes to HYBRIDOPT_SCREENSHOT when that is set."""
    if not os.path.exists(CHROMIUM):
        if os.environ.get("HYBRIDOPT_CI"):
            pytest.fail(f"{CHROMIUM} is missing (.ci/run installs Debian's chromium)")
        pytest.skip(f"{CHROMIUM} is missing: apt-get install chromium")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(server.url + "/")
            page.wait_for_selector("#libraries tbody tr[data-library='rabbit_walk']")
            page.click("#libraries tbody tr[data-library='rabbit_walk']")
            page.wait_for_function("window.gaitPage.library === 'rabbit_walk' && window.gaitPage.reference")
            page.wait_for_function("window.gaitPage.reference.gaits[0] === 'v0_550'")
            before = page.evaluate("[window.gaitPage.plotted, window.gaitPage.checksum]")
            page.focus("#speed")
            for _ in range(30):
                page.keyboard.press("ArrowRight")
            page.wait_for_function(
                f"window.gaitPage.plotted > {before[0]} && window.gaitPage.checksum !== {before[1]} "
                "&& window.gaitPage.reference.speed > 0.65"
            )
            assert page.locator("#plot-outputs canvas").count() == 1
            assert page.locator("#plot-torques canvas").count() == 1
            page.fill("#job-speeds", "0.45 0.55")
            page.fill("#job-name", "rabbit_page")
            page.fill("#job-token", TOKEN)
            page.click("#job-submit")
            page.wait_for_function(
                "['succeeded', 'failed', 'cancelled'].includes(document.querySelector('#job-status').dataset.state)",
                timeout=120_000,
            )
            assert page.locator("#job-status").get_attribute("data-state") == "succeeded"
            assert page.locator("#job-rows tbody tr").count() == 2
            page.wait_for_selector("#libraries tbody tr[data-library='rabbit_page']")
            page.wait_for_timeout(1500)  # the meshcat page draws its first frames
            shot = Path(os.environ.get("HYBRIDOPT_SCREENSHOT", tmp_path / "service.png"))
            page.screenshot(path=str(shot), full_page=True)
            assert shot.stat().st_size > 10_000
            page.goto(server.url + "/docs")  # the vendored Swagger UI draws the operations, offline
            page.get_by_text("/libraries/{lib}/reference", exact=True).wait_for()
        finally:
            browser.close()
    assert (served / "rabbit_page.h5").is_file()
