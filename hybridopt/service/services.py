"""The long-lived parts of a running server: the job store, the catalog of libraries, the renders, the job runner
and the cache of reference answers, started together by the application's lifespan and closed together at its end.
"""

from __future__ import annotations

from hybridopt.service.answer_cache import AnswerCache
from hybridopt.service.catalog import Catalog
from hybridopt.service.jobs import JobManager
from hybridopt.service.renders import Renders
from hybridopt.service.settings import Settings
from hybridopt.service.store import JobStore

REFERENCE_CACHE_BYTES = 64 * 2**20  # answers kept, by size: one answer may be tens of MB


class Services:
    """What the routes use, made when the application starts and closed when it stops."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.store = JobStore(settings.root)
        self.catalog = Catalog(settings.root, settings.robots, self.store)
        self.renders = Renders(self.catalog)
        self.jobs = JobManager(
            settings.root,
            self.store,
            scheduler=settings.scheduler,
            workers=settings.workers,
            max_running=settings.max_running,
            max_queued=settings.max_queued,
        )
        self.references = AnswerCache(REFERENCE_CACHE_BYTES)

    def close(self) -> None:
        self.jobs.close()
        self.catalog.close()
        self.store.close()
