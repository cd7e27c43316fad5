"""A served gait library (``hybridopt serve``) through the reader API's interface: ``LibraryClient(url)``.

``speeds``, ``names``, ``nearest``, ``interpolate`` and ``reference`` answer as :class:`hybridopt.gaitlib.GaitLibrary`
and the service's ``/reference`` do, from the server's numbers. Only httpx and numpy are needed (the Bézier helpers
of :mod:`hybridopt.bezier` are numpy alone), so a consumer can use a library without h5py, CasADi or Pinocchio.

Everything is cached by the library's sha256: gaits in memory, and the file itself (:meth:`LibraryClient.fetch`)
on disk as ``<cache>/<sha256>.h5``, checked against that hash after download, so a library is downloaded once
whatever its name, and a changed library on the server is never confused with the old one.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import struct
import tempfile
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from hybridopt.gait_curves import StepCurves, check_interpolable, lerp, speed_bracket

DEFAULT_CACHE = Path(os.environ.get("HYBRIDOPT_CACHE", Path.home() / ".cache" / "hybridopt")) / "libraries"
_ARRAYS = {"t", "domain_index", "q", "v", "a", "tau", "contact_wrench", "contact_point", "outputs", "outputs_dot"}


class LibraryClientError(RuntimeError):
    """The server refused a request or is unreachable; the message carries its ``detail``."""


def is_url(text: str | os.PathLike[str]) -> bool:
    return str(text).startswith(("http://", "https://"))


class RemoteGait(StepCurves):
    """A gait as the server gives it, evaluated as :class:`hybridopt.gaitlib.Gait` is (:mod:`hybridopt.gait_curves`)."""

    def __init__(self, name: str, fields: dict[str, Any], interpolated: bool = False) -> None:
        self.name = name
        self.interpolated = interpolated
        self.fields = fields

    def __getattr__(self, key: str) -> Any:
        if key == "fields":
            raise AttributeError(key)
        try:
            return self.fields[key]
        except KeyError:
            raise AttributeError(key) from None

    def __repr__(self) -> str:
        kind = "interpolated " if self.interpolated else ""
        return f"<{kind}RemoteGait {self.name!r} speed={self.fields['speed']:g} m/s>"


class LibraryClient:
    """The library at ``url`` (``http://HOST:PORT/libraries/NAME``); ``token`` for a server that requires one."""

    def __init__(
        self,
        url: str,
        token: str | None = None,
        cache_dir: str | os.PathLike[str] | None = None,
        timeout: float = 30.0,
        client: httpx.Client | None = None,
    ) -> None:
        self.url = url.rstrip("/")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = client or httpx.Client(timeout=timeout, headers=headers)
        self.cache_dir = Path(cache_dir) if cache_dir is not None else DEFAULT_CACHE
        self._gaits: dict[tuple[str, str], RemoteGait] = {}
        self.refresh()

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> LibraryClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _get(self, path: str, **params: Any) -> httpx.Response:
        try:
            response = self._http.get(self.url + path, params=params or None)
        except httpx.HTTPError as exc:
            raise LibraryClientError(f"{self.url}{path}: {exc}") from exc
        if response.status_code >= 400:
            try:
                detail = response.json().get("detail", response.text)
            except ValueError:
                detail = response.text
            raise LibraryClientError(f"{self.url}{path}: HTTP {response.status_code}: {detail}")
        return response

    def refresh(self) -> None:
        """Read the metadata again (a library replaced on the server gets a new sha256, and new gaits)."""
        response = self._get("")
        try:
            metadata = response.json()
        except ValueError:
            metadata = None
        if not isinstance(metadata, dict) or not isinstance(metadata.get("gait_list"), list):
            raise LibraryClientError(
                f"{self.url}: not a served gait library (expected http://HOST:PORT/libraries/NAME, whose answer "
                "lists the library's gaits)"
            )
        self.metadata = metadata
        gaits = sorted(self.metadata["gait_list"], key=lambda g: (g["speed"], g["name"]))
        self._names = [g["name"] for g in gaits]
        self._speeds = np.array([g["speed"] for g in gaits], dtype=float)

    @property
    def sha256(self) -> str:
        return self.metadata["sha256"]

    @property
    def names(self) -> list[str]:
        return list(self._names)

    @property
    def speeds(self) -> np.ndarray:
        return self._speeds.copy()

    def __len__(self) -> int:
        return len(self._names)

    def gait(self, name: str) -> RemoteGait:
        """The stored gait ``name`` (one of :attr:`names`; LibraryClientError for any other name)."""
        if name not in self._names:
            raise LibraryClientError(f"{self.url}: no gait {name!r}; gaits: {', '.join(self._names)}")
        key = (self.sha256, name)
        if key not in self._gaits:
            raw = self._get(f"/gaits/{name}").json()
            fields = {
                k: np.asarray(v) if k in _ARRAYS or k in ("bezier", "domain_durations") else v for k, v in raw.items()
            }
            fields["domains"] = list(raw["domains"])
            self._gaits[key] = RemoteGait(name, fields)
        return self._gaits[key]

    def nearest(self, speed: float) -> RemoteGait:
        """The stored gait whose speed is closest (ties go to the slower gait), as ``GaitLibrary.nearest``."""
        return self.gait(self._names[int(np.argmin(np.abs(self._speeds - speed)))])

    def interpolate(self, speed: float) -> RemoteGait:
        """As ``GaitLibrary.interpolate``: the Bézier coefficients, durations and step length blended linearly by
        speed between the neighbouring gaits; no node arrays."""
        i, j, w = speed_bracket(self._speeds, speed)
        a, b = self.gait(self._names[i]), self.gait(self._names[j])
        check_interpolable(a, b)
        fields = {
            "speed": float(speed),
            "step_length": float(lerp(w, a.step_length, b.step_length)),
            "step_duration": float(lerp(w, a.step_duration, b.step_duration)),
            "domains": list(a.domains),
            "domain_durations": lerp(w, a.domain_durations, b.domain_durations),
            "bezier": lerp(w, a.bezier, b.bezier),
            "converged": a.converged and b.converged,
            "solver_status": "interpolated",
        }
        return RemoteGait(f"interpolated_{speed:g}", fields, interpolated=True)

    def reference(
        self, speed: float, rate: float = 200.0, periods: float = 2.0, interpolate: bool = False
    ) -> dict[str, Any]:
        """The server's ``/reference`` as numpy arrays (see hybridopt.service.references), asked for in the binary
        form: the same numbers as the JSON answer, without a decimal conversion of each on both sides."""
        response = self._get(
            "/reference",
            speed=speed,
            rate=rate,
            periods=periods,
            interpolate=str(bool(interpolate)).lower(),
            format="binary",
        )
        return read_binary_reference(response.content)

    def fetch(self) -> Path:
        """The library file in the local cache (``<cache>/<sha256>.h5``), downloaded once and checked against
        its sha256; open it with ``GaitLibrary.open`` for everything the reader API has."""
        sha = self.sha256
        path = self.cache_dir / f"{sha}.h5"
        if path.is_file():
            return path
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.cache_dir, prefix=f".{sha[:16]}.", suffix=".tmp")
        digest = hashlib.sha256()
        try:
            with os.fdopen(fd, "wb") as f, self._http.stream("GET", self.url + "/library.h5") as response:
                if response.status_code != 200:
                    raise LibraryClientError(f"{self.url}/library.h5: HTTP {response.status_code}")
                for chunk in response.iter_bytes():
                    digest.update(chunk)
                    f.write(chunk)
            if digest.hexdigest() != sha:
                raise LibraryClientError(
                    f"{self.url}/library.h5: downloaded sha256 {digest.hexdigest()}, the server said {sha} (the "
                    "library changed meanwhile? try again)"
                )
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path


def read_binary_reference(body: bytes) -> dict[str, Any]:
    """The fields of a ``/reference?format=binary`` answer: a 4-byte little-endian header length, the JSON header
    (every field but the arrays, and ``arrays``: each one's dtype, shape and byte offset after the header), then
    the arrays' bytes. The arrays are writable numpy arrays over one copy of the body."""
    if len(body) < 4:
        raise LibraryClientError(f"binary reference of {len(body)} bytes: no header")
    (length,) = struct.unpack_from("<I", body)
    if 4 + length > len(body):
        raise LibraryClientError(f"binary reference: header of {length} bytes in a body of {len(body)}")
    fields = json.loads(body[4 : 4 + length])
    data = bytearray(memoryview(body)[4 + length :])
    for key, spec in fields.pop("arrays").items():
        dtype, shape = np.dtype(spec["dtype"]), tuple(spec["shape"])
        fields[key] = np.frombuffer(data, dtype, math.prod(shape), spec["offset"]).reshape(shape)
    return fields
