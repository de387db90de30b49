"""apca: the .apca compressed-animation file format, its encoder, decoders and tools."""

from ._decode import decode, decode_frames, info, read, write
from ._decode_jax import jax_frames
from ._encode import encode, encode_chunks
from ._errors import ApcaError, ApcaFormatError, ApcaVersionError
from ._io import (
    Animation,
    AnimationHeader,
    iter_animation_chunks,
    read_animation,
    read_animation_header,
    write_animation,
)
from ._record import Record
from ._usd_export import reference_usd, to_usd
from ._usd_import import read_usd_animation

__all__ = [
    "Animation",
    "AnimationHeader",
    "ApcaError",
    "ApcaFormatError",
    "ApcaVersionError",
    "Record",
    "decode",
    "decode_frames",
    "encode",
    "encode_chunks",
    "info",
    "iter_animation_chunks",
    "jax_frames",
    "read",
    "read_animation",
    "read_animation_header",
    "read_usd_animation",
    "reference_usd",
    "to_usd",
    "write",
    "write_animation",
]
