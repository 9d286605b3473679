"""HTTP routers under /api/v1: thin, they call services and return schema models."""
