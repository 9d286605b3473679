"""Services: what the routers call. They join planner, fleet and storage, and raise small domain errors."""
