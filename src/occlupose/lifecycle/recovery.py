"""When a body is started again from its label (our additions; the paper keeps a body for as long as
its label lives). Each rule counts frames; :meth:`Recovery.lost` is asked before the fit,
:meth:`Recovery.wrong` after it, and a True starts the body again (``PersonTracker._start``, which
calls :meth:`Recovery.reset`).
"""

from __future__ import annotations

import numpy as np

from ..labelling import Label

__all__ = ["ASTRAY_S", "POOR_AGREEMENT", "POOR_S", "TURNED_FRAMES", "Recovery", "astray"]

#: A body whose pelvis stays outside its label's box (widened by the torso's radius) for this long
#: is started again from the label (seconds).
ASTRAY_S = 1.0
#: A body whose agreement with its pixels (:meth:`~occlupose.hypotheses.Likelihood.agreement`) stays
#: under POOR_AGREEMENT (it explains fewer than half of the pixels it is compared on) for more than
#: POOR_S seconds of frames not paused is started again from its label, its facing searched afresh.
POOR_AGREEMENT, POOR_S = 0.5, 1.0
#: Frames facing more than 120 degrees away from the walking direction before the body is turned round.
TURNED_FRAMES = 5


def astray(pose: np.ndarray, torso_radius_m: float, label: Label) -> bool:
    """The pelvis (``pose[:2]``) is outside the label's (x, y) box widened by the torso's radius: the
    body does not stand in the cells it is meant to explain (it followed a phantom, or the fragment
    it was built from)."""
    xy = pose[:2]
    return bool(np.any(xy < label.bbox_min_m[:2] - torso_radius_m) or np.any(xy > label.bbox_max_m[:2] + torso_radius_m))


class Recovery:
    """The frame counts of the restart rules of one body: paused (the torso hidden) for more than
    ``reinit_after_frames``; astray for more than ASTRAY_S; facing away from where it walks for
    TURNED_FRAMES; explaining its pixels poorly for more than POOR_S."""

    def __init__(self, reinit_after_frames: int, fps: float):
        self.paused_after = reinit_after_frames
        self.astray_after = max(1, int(round(ASTRAY_S * fps)))
        self.poor_after = max(1, int(round(POOR_S * fps)))
        self.reset()

    def reset(self) -> None:
        self.paused_frames = self.turned_frames = self.astray_frames = self.poor_frames = 0

    def lost(self, paused: bool, is_astray: bool) -> bool:
        """Before the fit: paused too long (III-D pauses a body whose torso is hidden; ours starts it
        again from the label) or astray too long. Counts this frame."""
        self.paused_frames = self.paused_frames + 1 if paused else 0
        self.astray_frames = self.astray_frames + 1 if is_astray else 0
        return self.paused_frames > self.paused_after or self.astray_frames > self.astray_after

    def wrong(self, yaw: float, heading: float | None, confidence: float) -> bool:
        """After the fit: the body faces away from where the label walks (front and back look alike;
        started again facing the walking direction), or it explains its pixels poorly (started again
        with its facing searched afresh: the one it has may be what keeps it wrong). Counts this frame."""
        turned = heading is not None and np.cos(yaw - heading) < -0.5
        self.turned_frames = self.turned_frames + 1 if turned else 0
        self.poor_frames = self.poor_frames + 1 if confidence < POOR_AGREEMENT else 0
        return self.turned_frames >= TURNED_FRAMES or self.poor_frames > self.poor_after
