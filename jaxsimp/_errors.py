"""The one error hierarchy of the project: every failure caused by bad data, not by misuse.

Misuse that is visible before any work (a negative count, an unknown method) raises
`ValueError` or `TypeError` naming the argument; data that cannot be processed raises a
`JaxsimpError`. The `apca` codec derives `ApcaError` from it, so one `except JaxsimpError`
catches every data failure of both packages (the CLIs map it to exit code 1).
"""


class JaxsimpError(Exception):
    """Base class of every error raised by jaxsimp and apca for bad data (not for misuse)."""


class PointFileError(JaxsimpError):
    """A point file cannot be read (missing, malformed, or without points)."""


class PointCloudError(JaxsimpError):
    """The point cloud cannot be simplified (empty, non-finite, too small, collinear)."""


class ReconstructionError(JaxsimpError):
    """The points cannot be triangulated (too few, non-finite, or no triangle found)."""


class OutlierWarning(UserWarning):
    """A point lies so far from the rest of its cloud or frame (`jaxsimp.internal.far_points`)
    that statistics relative to the bounding box (error targets, flatness, costs) are set by it,
    not by the shape."""
