"""The reader interface: every format streams :class:`EventChunk` s in file order.

A reader never loads a whole recording: ``Recording.chunks()`` yields bounded chunks, and the
windowing layer (:mod:`evcollide.host.windows`) sorts slightly out-of-order events and rejects
backward jumps, naming the file and the ``origin`` (line or byte offset) of the culprit.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from evcollide.golden.types import Camera, Imu

__all__ = ["EventChunk", "Recording", "DEFAULT_CHUNK_EVENTS", "STANDARD_GRAVITY",
           "first_bad", "reason"]

DEFAULT_CHUNK_EVENTS = 1 << 18
#: m/s^2 per g: readers of files that store the accelerometer in m/s^2 convert to g (the unit
#: of :class:`evcollide.golden.types.Imu` from AEDAT4).
STANDARD_GRAVITY = 9.80665


def first_bad(*checks) -> tuple[int, str] | None:
    """``checks``: (bad_mask, message_fn(index)); the earliest flagged row and its message
    (ties go to the earlier check), or None: how readers name the first bad event."""
    best = None
    for mask, msg in checks:
        idx = np.flatnonzero(mask)
        if idx.shape[0] and (best is None or idx[0] < best[0]):
            best = (int(idx[0]), msg)
    return None if best is None else (best[0], best[1](best[0]))


def reason(e: BaseException) -> str:
    """The first line of an exception's text (its type when it has none), for a one-line
    InputError about a library's failure."""
    text = " ".join(str(a) for a in e.args) if e.args else type(e).__name__
    return text.splitlines()[0] if text else type(e).__name__


@dataclass
class EventChunk:
    """``events``: EVENT_DTYPE array in file order. ``origin``: int64 array, one per event,
    the 1-based line number (text formats) or byte offset (binary formats) it came from."""

    events: np.ndarray
    origin: np.ndarray


class Recording(abc.ABC):
    """An opened recording. Subclasses set ``format``, ``origin_kind`` ("line" or "byte"),
    and the frame size when the file states it."""

    format: str = "?"
    origin_kind: str = "line"

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.width: int | None = None
        self.height: int | None = None

    @abc.abstractmethod
    def chunks(self, chunk_events: int = DEFAULT_CHUNK_EVENTS) -> Iterator[EventChunk]:
        """Stream the events in file order, ``chunk_events`` at most per chunk."""

    def imu(self) -> Imu | None:
        """IMU samples stored in the recording itself (gyro in rad/s), or None."""
        return None

    def camera(self) -> Camera | None:
        """A camera model stored with the recording (frame size and, where known,
        intrinsics), or None."""
        if self.width is None or self.height is None:
            return None
        return Camera(self.width, self.height)

    def where(self, origin: int) -> str:
        """``file:line N`` / ``file:byte N`` for error messages."""
        return f"{self.path}:{'' if self.origin_kind == 'line' else 'byte '}{int(origin)}"
