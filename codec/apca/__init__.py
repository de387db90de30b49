"""apca: the .apca compressed-animation file format, its encoder, decoders and tools.

Imports are lazy (PEP 562): `import apca` loads no JAX, numba, USD or trimesh; each name loads
its module on first use, and decoding a codec-1 file needs none of them.
"""

from __future__ import annotations

import importlib
import typing

__version__ = "0.1.0"

# Public name -> the private module that defines it.
_EXPORTS = {
    "Animation": "_io",
    "AnimationHeader": "_io",
    "ApcaError": "_errors",
    "ApcaFormatError": "_errors",
    "ApcaVersionError": "_errors",
    "DEFAULT_BITS": "_encode",
    "DEFAULT_KG": "_search",
    "Record": "_record",
    "decode": "_decode",
    "decode_frames": "_decode",
    "encode": "_encode",
    "encode_chunks": "_encode",
    "info": "_decode",
    "iter_animation_chunks": "_io",
    "jax_frames": "_decode_jax",
    "read": "_decode",
    "read_animation": "_io",
    "read_animation_header": "_io",
    "read_usd_animation": "_usd_import",
    "reference_usd": "_usd_export",
    "streamed_errors": "_analysis",
    "to_usd": "_usd_export",
    "write": "_decode",
    "write_animation": "_io",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> typing.Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'apca' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


if typing.TYPE_CHECKING:
    from ._analysis import streamed_errors as streamed_errors
    from ._decode import decode as decode
    from ._decode import decode_frames as decode_frames
    from ._decode import info as info
    from ._decode import read as read
    from ._decode import write as write
    from ._decode_jax import jax_frames as jax_frames
    from ._encode import DEFAULT_BITS as DEFAULT_BITS
    from ._encode import encode as encode
    from ._encode import encode_chunks as encode_chunks
    from ._errors import ApcaError as ApcaError
    from ._errors import ApcaFormatError as ApcaFormatError
    from ._errors import ApcaVersionError as ApcaVersionError
    from ._io import Animation as Animation
    from ._io import AnimationHeader as AnimationHeader
    from ._io import iter_animation_chunks as iter_animation_chunks
    from ._io import read_animation as read_animation
    from ._io import read_animation_header as read_animation_header
    from ._io import write_animation as write_animation
    from ._record import Record as Record
    from ._search import DEFAULT_KG as DEFAULT_KG
    from ._usd_export import reference_usd as reference_usd
    from ._usd_export import to_usd as to_usd
    from ._usd_import import read_usd_animation as read_usd_animation
