"""Control: the NMPC row follower (thesis 5.2.2) and the fallback controller (thesis 5.1)."""

from rowbag.control.fallback import FallbackController, lane_centre_pose
from rowbag.control.nmpc import NmpcController

__all__ = ["FallbackController", "NmpcController", "lane_centre_pose"]
