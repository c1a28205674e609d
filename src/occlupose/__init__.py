"""occlupose: 3D skeletons of partially occluded people from depth cameras.

An implementation of Dib & Charpillet, "Pose Estimation For A Partially Observable Human Body From
RGB-D Cameras" (IROS 2015). Stage 1 is :mod:`occlupose.grid`, stage 2 :mod:`occlupose.labelling`.
"""

from .camera import Camera, Intrinsics
from .errors import DepthImageError, OcclusionPoseError, SequenceFormatError
from .grid import GridBox, GridConfig, HMMParams, ObservationParams, OccupancyGrid
from .labelling import Labeller, LabellingParams, LabelTracker

__version__ = "0.1.0"
__all__ = ["Camera", "Intrinsics", "DepthImageError", "OcclusionPoseError", "SequenceFormatError", "GridBox",
           "GridConfig", "HMMParams", "ObservationParams", "OccupancyGrid", "Labeller", "LabellingParams", "LabelTracker"]
