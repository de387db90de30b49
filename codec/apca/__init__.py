"""apca: the .apca compressed-animation file format, its encoder, decoders and tools."""

from ._errors import ApcaError, ApcaFormatError, ApcaVersionError
from ._record import Record

__all__ = ["ApcaError", "ApcaFormatError", "ApcaVersionError", "Record"]
