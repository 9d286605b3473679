"""Missions as a server process runs them.

- :mod:`backend.missions.state`: the states and the moves between them.
- :mod:`backend.missions.run`: one mission executed through a fleet adapter.
- :mod:`backend.missions.manager`: this process's runs.
- :mod:`backend.missions.recorder`: what a run stores, off the event loop.
"""
