"""apca: the .apca compressed-animation file format, its encoder, decoders and tools."""

from ._errors import ApcaError, ApcaFormatError, ApcaVersionError
from ._io import Animation, iter_animation_chunks, read_animation, write_animation
from ._record import Record

__all__ = [
    "Animation",
    "ApcaError",
    "ApcaFormatError",
    "ApcaVersionError",
    "Record",
    "iter_animation_chunks",
    "read_animation",
    "write_animation",
]
