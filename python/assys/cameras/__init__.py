"""Acquisition: AXIS/VAPIX motion-JPEG cameras and synchronised picture sets.

Owns step 1-2 of the pipeline (see docs/cameras.md): :class:`MjpegCamera` keeps one stream per
camera open and decodes it, :class:`SyncedRig` turns N cameras into synchronised sets (or says
why it cannot), and :mod:`assys.cameras.recording` records sessions and reads them back. Only
what talks to real cameras lives here; the virtual cameras that serve a frame source over the
same HTTP endpoints are fixtures in :mod:`assys.sim.virtual_cameras`.
"""

from .frame import Frame
from .mjpeg import CameraError, CameraHealth, MjpegCamera, SnapshotCamera
from .synced_rig import SyncedRig, SyncResult

__all__ = [
    "Frame",
    "CameraError",
    "CameraHealth",
    "MjpegCamera",
    "SnapshotCamera",
    "SyncedRig",
    "SyncResult",
]
