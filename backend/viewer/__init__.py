"""The 3-D view (viser): scene drawing (:mod:`.scene`), its geometry and colours, and the server component
(:mod:`.service`) that the app's lifespan opens and the :mod:`backend.routers.viewer` bridge exposes."""

from backend.viewer.service import ViewerService

__all__ = ["ViewerService"]
