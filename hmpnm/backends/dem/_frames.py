"""Length-prefixed framing shared by the DEM workers and their clients.

A frame is

    8 bytes   struct '<II'  : (json_len, bin_len)
    json_len  UTF-8 JSON    : the header, a dict; header["_arrays"] lists the
                              numpy arrays carried in the binary part as
                              [name, dtype-str, shape] in order
    bin_len   raw bytes     : the arrays' C-contiguous little-endian data

Why not line-delimited JSON: positions of 2601 particles as JSON text cost
~3 ms to encode/decode and lose bits unless repr'd; raw float64 is exact and
~50 us.  The JSON header stays human-readable for debugging.

Only the standard library and numpy are used, so this file can be imported
by the worker (Debian /usr/bin/python3, which has no hmpnm) and by any client.
"""

import json
import struct

import numpy as np

_HDR = struct.Struct("<II")
MAX_FRAME = 1 << 30


def encode(header: dict, arrays: dict | None = None) -> bytes:
    """Return bytes of one frame. arrays: dict name -> ndarray."""
    header = dict(header)
    meta = []
    chunks = []
    for name, arr in (arrays or {}).items():
        arr = np.ascontiguousarray(arr)
        if arr.dtype.byteorder == ">":
            arr = arr.astype(arr.dtype.newbyteorder("<"))
        meta.append([name, arr.dtype.str, list(arr.shape)])
        chunks.append(arr.tobytes())
    header["_arrays"] = meta
    js = json.dumps(header, allow_nan=True).encode("utf-8")
    body = b"".join(chunks)
    return _HDR.pack(len(js), len(body)) + js + body


def decode_payload(js_bytes: bytes, bin_bytes: bytes) -> tuple[dict, dict]:
    """The header and arrays of one frame's JSON and binary parts."""
    header = json.loads(js_bytes.decode("utf-8"))
    arrays = {}
    off = 0
    for name, dt, shape in header.pop("_arrays", []):
        dt = np.dtype(dt)
        cnt = int(np.prod(shape)) if shape else 1
        nb = cnt * dt.itemsize
        arrays[name] = (
            np.frombuffer(bin_bytes, dtype=dt, count=cnt, offset=off).reshape(shape).copy()
        )
        off += nb
    if off != len(bin_bytes):
        raise ValueError("frame binary length mismatch")
    return header, arrays


def read_exact_blocking(f, n: int) -> bytes:
    """Read n bytes from a binary file object (worker side); b'' at EOF."""
    buf = bytearray()
    while len(buf) < n:
        chunk = f.read(n - len(buf))
        if not chunk:
            return bytes(buf)
        buf += chunk
    return bytes(buf)


def read_frame_blocking(f):
    """Worker side: read one frame from a binary stream. None at clean EOF."""
    hdr = read_exact_blocking(f, _HDR.size)
    if not hdr:
        return None
    if len(hdr) < _HDR.size:
        raise EOFError("truncated frame header")
    jl, bl = _HDR.unpack(hdr)
    if jl + bl > MAX_FRAME:
        raise ValueError("frame too large")
    js = read_exact_blocking(f, jl)
    bb = read_exact_blocking(f, bl)
    if len(js) < jl or len(bb) < bl:
        raise EOFError("truncated frame")
    return decode_payload(js, bb)


HEADER_SIZE = _HDR.size
unpack_header = _HDR.unpack
