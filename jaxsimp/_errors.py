"""The one error hierarchy of the project; `apca` derives its own errors from it."""


class JaxsimpError(Exception):
    """Base class of every error raised by jaxsimp and apca for bad data (not for misuse)."""
