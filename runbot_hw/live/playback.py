"""``runbot log play``: a log served to Foxglove in its own time base, paced as it was
recorded (or ``speed`` times faster), so an old run shows as a live one did.

Each message goes out with its logged ``log_time`` (a simulated run's simulated time from its
stated epoch, a board run's host time), so two played logs of simulated runs line up as
their files do. Topics the live view does not serve (another program's MCAP), and messages
that are not JSON, are skipped and counted; a pause longer than :data:`MAX_GAP_S` is played
as that long. Nothing is served back to the log: a played run has no parameters or services.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from runbot_hw.errors import RunbotError
from runbot_hw.live.server import TOPICS
from runbot_hw.live.view import LiveView
from runbot_hw.recording.reader import MAX_RECORD_BYTES, ScanState, json_message, messages

MAX_GAP_S = 5.0
"""A longer pause between two messages (a host clock that stepped, a run stopped for a while)
is played as this long, and counted."""


@dataclass
class Played:
    sent: int = 0
    skipped: int = 0
    """Messages of topics the live view does not serve, or not JSON (its channels are)."""
    gaps: int = 0
    """Pauses longer than :data:`MAX_GAP_S` (log time) shortened to it."""
    lost: int = 0
    """Messages the server could not take in time."""
    log_s: float = 0.0
    """Seconds of the log played (its own time)."""


def wait_for_client(view: LiveView, announce: Callable[[], None],
                    poll_s: float = 0.1) -> None:
    """Return once a Foxglove client has subscribed to a topic; RunbotError when the live
    view's server process has ended meanwhile."""
    announce()
    while not (status := view.status())["subscriptions"]:
        if not status["running"]:
            raise RunbotError("the live view's server process ended before a client came")
        time.sleep(poll_s)


def _is_json(data: bytes) -> bool:
    """Whether a payload is JSON a Foxglove client can decode (the reader's own decoding,
    nesting bounded)."""
    try:
        json_message(data)
    except ValueError:  # also NestedTooDeep and a payload that is not UTF-8
        return False
    return True


def play(path: Path, view: LiveView, speed: float = 1.0, start_s: float | None = None,
         end_s: float | None = None, limit: int = MAX_RECORD_BYTES,
         progress: Callable[[float], None] | None = None) -> tuple[Played, ScanState]:
    """Send the log's messages in ``[start_s, end_s)`` (seconds after its first message) to
    ``view``, each when its log time comes, ``speed`` times real time; ``progress`` is told
    the log seconds played after each message."""
    played, state = Played(), ScanState(limit=limit)
    served, origin, wall, last_ns = set(TOPICS), None, 0.0, 0
    for m in messages(path, None, start_s, end_s, state):
        if m.topic not in served or m.encoding != "json" or not _is_json(m.data):
            played.skipped += 1
            continue
        if origin is None:
            origin, wall, last_ns = m.log_ns, time.monotonic(), m.log_ns
        gap_s = (m.log_ns - last_ns) / 1e9
        if gap_s > MAX_GAP_S:  # play the gap as MAX_GAP_S: move the wall origin up
            wall -= (gap_s - MAX_GAP_S) / speed
            played.gaps += 1
        last_ns = max(last_ns, m.log_ns)
        played.log_s = (m.log_ns - origin) / 1e9
        delay = wall + played.log_s / speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if view.send(m.topic, m.data, m.log_ns):
            played.sent += 1
        else:
            played.lost += 1
        if progress is not None:
            progress(played.log_s)
    return played, state
