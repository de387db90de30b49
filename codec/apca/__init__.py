"""apca: the .apca compressed-animation file format, its encoder, decoders and tools."""

from ._decode import decode, decode_frames, info, read, write
from ._encode import encode
from ._errors import ApcaError, ApcaFormatError, ApcaVersionError
from ._jax import jax_frames
from ._record import Record

__all__ = [
    "ApcaError",
    "ApcaFormatError",
    "ApcaVersionError",
    "Record",
    "decode",
    "decode_frames",
    "encode",
    "info",
    "jax_frames",
    "read",
    "write",
]
