"""Byte-layout constants of the .apca format; spec/apca.md is checked against this module."""

import struct

MAGIC = b"APCA"
MAJOR = 1
MINOR = 2

# Preamble: magic, major, minor, flags, total length, table length, table CRC-32 (little-endian).
PREAMBLE = struct.Struct("<4sBBHIII")
PREAMBLE_SIZE = PREAMBLE.size  # 20 bytes
KNOWN_FLAGS = 0x0000  # every preamble flag bit is reserved in 1.0

# Chunk table entry flags.
CHUNK_REQUIRED = 0x01

# Chunk type ids.
HEAD = 1
MEAN = 2
BASES = 3
COEFFS = 4
AFFINE = 5
FACES = 6
META = 7
CHUNK_NAMES = {
    HEAD: "HEAD",
    MEAN: "MEAN",
    BASES: "BASES",
    COEFFS: "COEFFS",
    AFFINE: "AFFINE",
    FACES: "FACES",
    META: "META",
}

# Lossless-stage codec ids (HEAD key "entropy").
ENTROPY_ZSTD_PLANES = 1
ENTROPY_ANS_BLOCKS = 2  # 1.1: rANS blocks with prediction (spec §6.3)
ENTROPY_ANS_CONTEXT = 3  # 1.2: codec 2 with parent contexts and sign-skewed models (spec §6.5)
ANS_CODECS = (ENTROPY_ANS_BLOCKS, ENTROPY_ANS_CONTEXT)

# Spatial predictors of entropy codec 2 (HEAD key "predict").
PREDICT_INDEX = 0
PREDICT_MESH = 1

# Implementation limits of this decoder (format limits are those of the u32 fields).
MAX_FILE_SIZE = 2**32 - 1
MAX_TABLE_SIZE = 1 << 16
MAX_CHUNKS = 256
MAX_FRAMES = 1 << 24
MAX_VERTICES = 1 << 26
MAX_BASES_PER_AXIS = 4096
MAX_FACES = 1 << 27
MAX_VALUES = 1 << 31  # integers in one entropy-coded stream
