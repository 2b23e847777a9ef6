"""retarget_lab: facial retargeting from mocap markers to blendshape weights (RBF networks and MLPs)."""

from retarget_lab.errors import RetargetError
from retarget_lab.pipeline.session import CaptureSession

__all__ = ["CaptureSession", "RetargetError"]
__version__ = "0.1.0"
