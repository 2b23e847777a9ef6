"""retarget_lab: facial retargeting from mocap markers to blendshape weights (RBF networks and MLPs)."""

from retarget_lab.data.session import CaptureSession
from retarget_lab.errors import RetargetError

__all__ = ["CaptureSession", "RetargetError"]
__version__ = "0.1.0"
