"""What lives for the whole life of the app: settings, database, content store, mission manager."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from functools import cached_property
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from backend.heavy import HeavyWork
from backend.idempotency import Receipts
from backend.services.files import ContentStore
from backend.services.plans import PlannerCache
from backend.settings import Settings


@dataclass
class AppContext:
    settings: Settings
    engine: Engine
    sessions: sessionmaker[Session]
    store: ContentStore
    planners: PlannerCache = field(default_factory=PlannerCache)
    """Cost-to-go of recent plans, so that a new start is answered without a new search."""
    missions: Any = None
    """The :class:`backend.missions.manager.MissionManager` (set in the lifespan)."""
    coordinator: Any = None
    """The :class:`backend.coordination.Coordinator`: leases and operator commands across processes."""
    heavy: HeavyWork = field(default_factory=HeavyWork)
    """The bounded pool that maps, plans, comparisons, surveys and exports run on."""
    extras: dict[str, Any] = field(default_factory=dict)
    started_at: datetime = field(default_factory=lambda: datetime.now(UTC))
    """When this app started (``/health`` tells it, so a page knows a restart from a slow answer)."""

    @cached_property
    def receipts(self) -> Receipts:
        """Operator commands by ``Idempotency-Key``: a repeat waits for its first request's answer as long as a
        command may wait for the process that executes it, twice over."""
        return Receipts(self.sessions, wait_s=2 * self.settings.command_timeout_s)
