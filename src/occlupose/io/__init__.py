"""Reading and writing depth recordings (the edge of the package: kernels never import it)."""

from .depth_png import read_depth_png, write_depth_png
from .sequence import (
    Frame,
    GroundTruth,
    SequenceInfo,
    SequenceReader,
    SequenceWriter,
    SkippedFrameWarning,
    open_sequence,
    read_groundtruth,
    read_sequence_info,
)

__all__ = ["read_depth_png", "write_depth_png", "Frame", "GroundTruth", "SequenceInfo", "SequenceReader",
           "SequenceWriter", "SkippedFrameWarning", "open_sequence", "read_groundtruth", "read_sequence_info"]
