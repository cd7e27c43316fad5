"""What the service draws or converts from a library with its robot: figures (PNG), the meshcat page and the
robot_rl export. These need Pinocchio (and matplotlib, meshcat), so they are imported only when first asked for,
made one at a time, and kept by the library's sha256, since the same file always gives the same bytes.
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
import threading
import zipfile
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

import yaml

from hybridopt.service.catalog import Catalog, Entry

KEEP_BYTES = 64 * 2**20  # rendered answers kept in memory, at most
CACHE_DIR = ".cache"  # under the served directory: the meshcat pages, too large to keep in memory


class NoRobotError(LookupError):
    """The served robots directory has no robot file for the library's robot."""


class Renders:
    def __init__(self, catalog: Catalog) -> None:
        self.catalog = catalog
        self._lock = threading.Lock()
        self._cache: OrderedDict[tuple[str, ...], bytes] = OrderedDict()
        self._contexts: dict[str, object] = {}

    def _cached(self, key: tuple[str, ...], make: Callable[[], bytes]) -> bytes:
        with self._lock:  # one rendering at a time: each is CPU-bound, and matplotlib's font cache is shared
            if key in self._cache:
                self._cache.move_to_end(key)
                return self._cache[key]
            data = make()
            self._cache[key] = data
            while sum(map(len, self._cache.values())) > KEEP_BYTES and len(self._cache) > 1:
                self._cache.popitem(last=False)
            return data

    def context(self, entry: Entry):
        """The library with its robot and stored problem (:class:`hybridopt.viz.context.LibraryContext`)."""
        if entry.sha256 in self._contexts:
            return self._contexts[entry.sha256]
        from hybridopt.library_problem import problem_of
        from hybridopt.model.robot import load_robot
        from hybridopt.viz.context import LibraryContext

        robot_file = self.catalog.robot_file(entry.library.header.robot)
        if robot_file is None:
            raise NoRobotError(f"no robots/{entry.library.header.robot}/robot.yaml in the served robots directory")
        ctx = LibraryContext(entry.library, load_robot(robot_file), problem_of(entry.library, robot_file), entry.path)
        self._contexts[entry.sha256] = ctx
        return ctx

    def plot_png(self, entry: Entry, gait: str, kind: str) -> bytes:
        def make() -> bytes:
            from hybridopt.viz.figures import gait_figure, library_figure

            ctx = self.context(entry)
            fig = library_figure(ctx) if kind == "library" else gait_figure(ctx, ctx.library.gait(gait))
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=80)
            return buf.getvalue()

        return self._cached((entry.sha256, "png", kind, "" if kind == "library" else gait), make)

    def view_html(self, entry: Entry, gait: str, steps: int = 2, fps: float = 30.0) -> Path:
        """The meshcat page's file in the served directory's cache (written once per content, atomically)."""
        path = self.catalog.root / CACHE_DIR / entry.sha256[:16] / f"{gait}.html"
        with self._lock:
            if path.is_file():
                return path
            from hybridopt.viz.meshcat_view import GaitViewer
            from hybridopt.viz.playback import build_playback

            ctx = self.context(entry)
            playback = build_playback(ctx.robot, ctx.library.gait(gait), steps=steps, fps=fps)
            with GaitViewer(ctx.robot, serve=False) as viewer:
                html = viewer.html(playback)
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
            try:
                with os.fdopen(fd, "w", encoding="utf-8") as f:
                    f.write(html)
                os.chmod(tmp, 0o644)  # mkstemp makes 0600
                os.replace(tmp, path)
            except BaseException:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
                raise
            return path

    def robot_rl_zip(self, entry: Entry, gait: str) -> bytes:
        """The gait in robot_rl's trajectory format (``hybridopt export``), one YAML file in a zip."""

        def make() -> bytes:
            from hybridopt.export.robot_rl import gait_document

            ctx = self.context(entry)
            title = f"{entry.name}_{gait}"
            doc, _ = gait_document(ctx, ctx.library.gait(gait), title)
            text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120)
            buf = io.BytesIO()
            with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr(f"{title}.yaml", text)
            return buf.getvalue()

        return self._cached((entry.sha256, "robot_rl", gait), make)
