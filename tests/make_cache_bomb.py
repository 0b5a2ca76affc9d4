"""Write a reference-cache entry that decompresses far beyond its declared arrays (issue 28).

A cache entry is an ``.npz``: a ZIP of ``.npy`` members. :func:`write_bomb_entry` writes
a real entry's members unchanged except one, whose ``.npy`` header declares a huge array
(by default 35000 x 35000 int32, 4.9 GB) and whose data is that many zero bytes,
deflated: about 4.6 MB on disk. A reader that trusts the header allocates 4.9 GB and
decompresses it all before it can find that the array is not the frame's. The ZIP is
written by hand (ZIP64 sizes for the huge member), so nothing here ever holds or
compresses 4.9 GB: the deflate stream is one 1 MiB block of zeros, flushed so that it
repeats byte for byte, written thousands of times. The huge member's CRC is left 0
(computing it means hashing 4.9 GB): a ZIP reader checks it only at the member's end,
after the decompression a bound must prevent.

``python tests/make_cache_bomb.py ENTRY.npz OUT.npz`` rewrites a stored entry as a bomb.
"""

from __future__ import annotations

import io
import json
import struct
import sys
import zipfile
import zlib

import numpy as np

#: The bomb member's declared array: 35000^2 int32 values are 4.9 GB (issue 28: "a 4.6 MB
#: cache entry that decompresses to 4.9 GB").
BOMB_SHAPE = (35000, 35000)
BOMB_DTYPE = "<i4"
_BLOCK = 2**20  # bytes of zeros per repeated deflate block
_ZIP64 = 0xFFFFFFFF
#: Members of at most this many zero bytes get their true CRC; larger ones 0 (see above).
_CRC_BYTES = 2**26


def npy_header(dtype: str, shape: tuple) -> bytes:
    """A version 1.0 ``.npy`` header declaring ``dtype`` and ``shape``."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": dtype, "fortran_order": False, "shape": tuple(shape)}
    )
    return header.getvalue()


def deflated_zeros(prefix: bytes, zeros: int) -> bytes:
    """A raw deflate stream of ``prefix`` and ``zeros`` zero bytes, built without
    compressing them all: after a full flush the block of each 1 MiB of zeros repeats."""
    compressor = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = compressor.compress(prefix) + compressor.flush(zlib.Z_FULL_FLUSH)
    block = compressor.compress(bytes(_BLOCK)) + compressor.flush(zlib.Z_FULL_FLUSH)
    rest = compressor.compress(bytes(zeros % _BLOCK)) + compressor.flush(zlib.Z_FINISH)
    return head + block * (zeros // _BLOCK) + rest


def _zip(members: list) -> bytes:
    """A ZIP of ``members``, each ``(name, method, crc, data, size)``; ZIP64 sizes for any
    member of 4 GiB or more (offsets and counts stay small)."""
    out, directory = bytearray(), bytearray()
    for name, method, crc, data, size in members:
        raw = name.encode()
        big = size >= _ZIP64 or len(data) >= _ZIP64
        extra = struct.pack("<HHQQ", 1, 16, size, len(data)) if big else b""
        sizes = (_ZIP64, _ZIP64) if big else (len(data), size)
        version = 45 if big else 20
        offset = len(out)
        out += struct.pack("<IHHHHHI", 0x04034B50, version, 0, method, 0, 0x21, crc)
        out += struct.pack("<IIHH", *sizes, len(raw), len(extra)) + raw + extra + data
        directory += struct.pack("<IHHHHHHI", 0x02014B50, version, version, 0, method, 0, 0x21, crc)
        directory += struct.pack("<IIHHHHHII", *sizes, len(raw), len(extra), 0, 0, 0, 0, offset)
        directory += raw + extra
    start = len(out)
    out += directory
    out += struct.pack(
        "<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), len(directory), start, 0
    )
    return bytes(out)


def write_bomb_entry(
    path,
    arrays: dict,
    meta: dict,
    member: str = "primitive_id",
    shape=BOMB_SHAPE,
    dtype=BOMB_DTYPE,
    *,
    header_only: bool = False,
) -> int:
    """Write the entry ``arrays`` and ``meta`` (as the cache stores them) to ``path`` with
    member ``member`` (``"meta"`` too) replaced by a deflated array of ``shape`` zeros, or
    (``header_only``) by its ``.npy`` header alone, stored: a small member whose header
    promises a huge array. Returns the size the ZIP directory declares for the member."""
    stored = {"meta": np.array(json.dumps(meta)), **arrays}
    members = []
    for name, array in stored.items():
        if name == member:
            header = npy_header(dtype, shape)
            if header_only:
                crc = zlib.crc32(header)
                members.append((f"{name}.npy", zipfile.ZIP_STORED, crc, header, len(header)))
                continue
            zeros = int(np.prod(shape)) * np.dtype(dtype).itemsize
            data = deflated_zeros(header, zeros)
            crc = zlib.crc32(bytes(zeros), zlib.crc32(header)) if zeros <= _CRC_BYTES else 0
            members.append((f"{name}.npy", zipfile.ZIP_DEFLATED, crc, data, len(header) + zeros))
        else:
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.asanyarray(array), allow_pickle=False)
            data = buffer.getvalue()
            members.append((f"{name}.npy", zipfile.ZIP_STORED, zlib.crc32(data), data, len(data)))
    with open(path, "wb") as fh:
        fh.write(_zip(members))
    return members[list(stored).index(member)][4]


def read_entry(path) -> tuple[dict, dict]:
    """The arrays and meta of a valid entry (to rewrite one as a bomb)."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if k != "meta"}
        meta = json.loads(str(data["meta"]))
    return arrays, meta


if __name__ == "__main__":
    source, target = sys.argv[1:3]
    declared = write_bomb_entry(target, *read_entry(source))
    print(f"wrote {target}: declares {declared} bytes")
