"""apca: the .apca compressed-animation file format, its encoder, decoders and tools."""

from ._errors import ApcaError, ApcaFormatError, ApcaVersionError
from ._record import Record
from ._usd_export import reference_usd, to_usd
from ._usd_import import read_usd_animation

__all__ = ["ApcaError", "ApcaFormatError", "ApcaVersionError", "Record", "read_usd_animation", "reference_usd", "to_usd"]
