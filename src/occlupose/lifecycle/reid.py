"""Re-identification (our addition): two people crossing, the one behind is hidden, their label is
lost, and a new label forms when they come out; the person lost nearby keeps their ID and body.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..body import BodyShape
from ..labelling import Label
from .acquisition import HEADING_FRAMES, velocity

__all__ = ["Lost", "LostPeople"]


@dataclass(frozen=True, eq=False)
class Lost:
    """A person whose label was lost: ID, last label centre (x, y) and velocity (m/s), when last seen (s), body."""

    person_id: int
    centre_xy: np.ndarray
    velocity_xy: np.ndarray
    seen_s: float
    shape: BodyShape


class LostPeople:
    """The people whose label is gone, by person ID, for ``window_s`` (0: off); a new label within
    ``gate_m`` of where one was heading is taken for them (:meth:`find`)."""

    def __init__(self, window_s: float, gate_m: float, min_person_cells: int, fps: float):
        self.window_s, self.gate_m, self.min_person_cells, self.fps = window_s, gate_m, min_person_cells, fps
        self.lost: dict[int, Lost] = {}

    def remember(self, person, history) -> None:
        """Remember a person whose label is gone."""
        self.lost[person.id] = self.as_lost(person, history)

    def as_lost(self, person, history) -> Lost:
        """Where a person was last seen, how fast their label walked (over its last person-sized frames), their body."""
        rows = [row for row in history if row[4] >= self.min_person_cells][-HEADING_FRAMES:]
        return Lost(person.id, person.centre[:2].copy(), velocity(rows, self.fps), person.last_seen_s, person.shape)

    def find(self, label: Label, present: set, timestamp_s: float, people: dict, histories: dict):
        """The person a new label is: the candidates are the people lost within ``window_s`` and
        those whose label is missing from this frame (``people``: label ID -> person, not in
        ``present``; stage 2 keeps a missing label for a while; ``histories``: label ID -> its
        observations); the one nearest to the new label, if within ``gate_m`` of where they were
        heading (walking on for at most 1 s), is taken for it. Returns ``(lost, key)``: the
        :class:`Lost` person or None, and the label ID of a missing label's person (whose body the
        caller ends) or None."""
        window = self.window_s
        self.lost = {k: v for k, v in self.lost.items() if timestamp_s - v.seen_s <= window}
        candidates = [(None, lost) for lost in self.lost.values()]
        candidates += [(key, self.as_lost(person, histories.get(key, []))) for key, person in people.items()
                       if key not in present and timestamp_s - person.last_seen_s <= window]
        best, best_distance = None, self.gate_m
        for key, lost in candidates:
            ahead = lost.centre_xy + lost.velocity_xy * min(timestamp_s - lost.seen_s, 1.0)
            distance = float(np.linalg.norm(label.centre_m[:2] - ahead))
            if distance <= best_distance:
                best, best_distance = (key, lost), distance
        if best is None:
            return None, None
        key, lost = best
        if key is None:
            del self.lost[lost.person_id]
        return lost, key
