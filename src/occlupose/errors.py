"""Exceptions raised at occlupose's boundaries.

Every error names what was expected and what was received, and, for files, the file.
"""

from __future__ import annotations


class OcclusionPoseError(Exception):
    """Base class of every error occlupose raises on purpose."""


class SequenceFormatError(OcclusionPoseError, ValueError):
    """A sequence folder or one of its files does not follow the documented format."""


class DepthImageError(SequenceFormatError):
    """A depth image is unreadable, truncated, of the wrong type or of the wrong size."""


class CameraPoseError(OcclusionPoseError, ValueError):
    """A recording's camera has no known world pose (no plausible floor in view and none given)."""
