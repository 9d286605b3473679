"""A mission's states and the moves between them: the one definition the executor, the services, the API
(``GET /missions/states``) and the page read.

``created`` -> ``running`` when started; ``running`` <-> ``paused`` (an operator's pause, a take-over, or the
executor asking for help); ``running`` or ``paused`` end ``completed``, ``failed`` or ``aborted``, or become
``interrupted`` when their server stops or loses its lease; an ``interrupted`` mission is started again
(``running``, from the segment after its last completed one).
"""

from __future__ import annotations

from enum import StrEnum


class MissionState(StrEnum):
    CREATED = "created"
    RUNNING = "running"
    PAUSED = "paused"
    COMPLETED = "completed"
    FAILED = "failed"
    ABORTED = "aborted"
    INTERRUPTED = "interrupted"

    @property
    def active(self) -> bool:
        """Executed by a server process now (its owner's lease holds it)."""
        return self in ACTIVE

    @property
    def final(self) -> bool:
        """Ended for good: nothing moves it again."""
        return self in FINAL

    def can_become(self, new: MissionState) -> bool:
        return new in TRANSITIONS[self]


ACTIVE = frozenset({MissionState.RUNNING, MissionState.PAUSED})
FINAL = frozenset({MissionState.COMPLETED, MissionState.FAILED, MissionState.ABORTED})
STARTABLE = frozenset({MissionState.CREATED, MissionState.INTERRUPTED})
_ENDINGS = FINAL | {MissionState.INTERRUPTED}
TRANSITIONS: dict[MissionState, frozenset[MissionState]] = {
    MissionState.CREATED: frozenset({MissionState.RUNNING}),
    MissionState.RUNNING: frozenset({MissionState.PAUSED} | _ENDINGS),
    MissionState.PAUSED: frozenset({MissionState.RUNNING} | _ENDINGS),
    MissionState.INTERRUPTED: frozenset({MissionState.RUNNING}),
    MissionState.COMPLETED: frozenset(),
    MissionState.FAILED: frozenset(),
    MissionState.ABORTED: frozenset(),
}


class IllegalTransition(RuntimeError):
    """A programming error: code tried a move the state machine does not have."""


def checked(old: MissionState | str, new: MissionState) -> MissionState:
    """``new``, after checking ``old -> new`` is a move of the state machine (raises IllegalTransition)."""
    if not MissionState(old).can_become(new):
        raise IllegalTransition(f"a mission cannot go from {old} to {new}")
    return new


def describe() -> dict[str, object]:
    """The state machine as data, for clients: every state, which are active and final, and the moves."""
    return {
        "states": [s.value for s in MissionState],
        "active": sorted(s.value for s in ACTIVE),
        "final": sorted(s.value for s in FINAL),
        "startable": sorted(s.value for s in STARTABLE),
        "transitions": {s.value: sorted(t.value for t in TRANSITIONS[s]) for s in MissionState},
    }
