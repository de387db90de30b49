"""Errors of the .apca codec: every library failure the CLI maps to exit code 1."""

from jaxsimp import JaxsimpError


class ApcaError(JaxsimpError):
    """Base class of all .apca errors (bad input files, unreadable caches, failed encodes)."""


class ApcaFormatError(ApcaError):
    """A byte stream that is not a valid .apca file.

    The message names the byte offset and what was expected against what was found.
    """

    def __init__(self, message: str, *, offset: int | None = None):
        self.offset = offset
        super().__init__(message if offset is None else f"at byte {offset}: {message}")


class ApcaVersionError(ApcaError):
    """A .apca file whose major version this decoder does not implement."""
