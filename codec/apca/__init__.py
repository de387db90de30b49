"""apca: the .apca compressed-animation file format, its encoder, decoders and tools.

Imports are lazy (PEP 562, through lazy_loader as in jaxsimp): `import apca` loads no JAX,
numba, USD or trimesh; each name loads its module on first use, and decoding a codec-1 file
needs none of them.
"""

import lazy_loader as _lazy

__version__ = "0.1.0"

__getattr__, __dir__, __all__ = _lazy.attach(
    __name__,
    submod_attrs={
        "_analysis": ["streamed_errors"],
        "_batch": [
            "BATCH_STREAM_BYTES",
            "BatchResult",
            "decode_many",
            "encode_many",
            "eval_many",
            "library_info",
            "read_manifest",
        ],
        "_connectivity": ["canonical_faces", "traversal_order"],
        "_dataset": ["Dataset", "pad_records"],
        "_decode": ["decode", "decode_frames", "info", "read", "write"],
        "_decode_jax": ["jax_frames"],
        "_encode": ["DEFAULT_BITS", "DEFAULT_SKIN", "encode", "encode_chunks"],
        "_errors": ["ApcaError", "ApcaFormatError", "ApcaVersionError"],
        "_gltf_export": ["to_gltf"],
        "_io": [
            "Animation",
            "AnimationHeader",
            "iter_animation_chunks",
            "read_animation",
            "read_animation_header",
            "write_animation",
        ],
        "_record": ["Record", "Skin", "quaternion_matrices"],
        "_search": ["DEFAULT_KG"],
        "_skin_codec": ["SKIN_BONES"],
        "_usd_export": ["reference_usd", "to_usd"],
        "_usd_import": ["UsdSkinning", "read_usd_animation", "read_usd_skinning"],
    },
)
__all__ = sorted(__all__)
