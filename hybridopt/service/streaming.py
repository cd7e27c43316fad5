"""Answers sent as a stream of :data:`CHUNK`-byte pieces with their length announced, and downloads under a file
name."""

from __future__ import annotations

from collections.abc import Iterator

from fastapi.responses import StreamingResponse

CHUNK = 64 * 1024


def _chunks(data: bytes) -> Iterator[bytes]:
    for i in range(0, len(data), CHUNK):
        yield data[i : i + CHUNK]


def stream(data: bytes, media_type: str, filename: str | None = None) -> StreamingResponse:
    """``data`` as a streamed answer of known length; with ``filename``, a download of that name."""
    headers = {"Content-Length": str(len(data))}
    if filename:
        headers["Content-Disposition"] = f'attachment; filename="{filename}"'
    return StreamingResponse(_chunks(data), media_type=media_type, headers=headers)
