"""LZF decompression (the codec of PCD ``binary_compressed``), in pure Python.

No LZF package is a dependency; the format is small enough to decode here. Literal runs and
non-overlapping back-references are copied as slices, so the loop runs once per token, not once
per byte (a 2.5 MB compressed Kinect frame decodes in well under a second).

Format: a control byte ``c``. ``c < 32``: copy the next ``c + 1`` literal bytes. Otherwise a
back-reference of length ``(c >> 5) + 2`` (``7`` means "add the next byte") starting
``((c & 0x1f) << 8) + next_byte + 1`` bytes back in the output.
"""

from __future__ import annotations

from models.errors import InvalidInput


def lzf_decompress(data: bytes, expected_size: int) -> bytes:
    """Decode ``data`` into exactly ``expected_size`` bytes; ``corrupt_file`` on any inconsistency."""
    out = bytearray(expected_size)
    ip, op, n = 0, 0, len(data)
    try:
        while ip < n:
            c = data[ip]
            ip += 1
            if c < 32:
                length = c + 1
                if ip + length > n or op + length > expected_size:
                    raise ValueError("literal run past the end")
                out[op : op + length] = data[ip : ip + length]
                ip += length
                op += length
                continue
            length = c >> 5
            if length == 7:
                length += data[ip]
                ip += 1
            ref = op - ((c & 0x1F) << 8) - data[ip] - 1
            ip += 1
            length += 2
            if ref < 0 or op + length > expected_size:
                raise ValueError("back-reference out of range")
            distance = op - ref
            if distance >= length:
                out[op : op + length] = out[ref : ref + length]
            else:
                # overlapping copy repeats the last `distance` bytes
                pattern = bytes(out[ref:op])
                out[op : op + length] = (pattern * (length // distance + 1))[:length]
            op += length
    except (IndexError, ValueError) as exc:
        raise InvalidInput(f"PCD: LZF data is corrupt ({exc})", code="corrupt_file") from exc
    if op != expected_size:
        raise InvalidInput(
            f"PCD: LZF data decodes to {op} bytes, the header says {expected_size}",
            code="corrupt_file",
        )
    return bytes(out)


def lzf_compress_literal(data: bytes) -> bytes:
    """A valid (uncompressed, literal-only) LZF stream; used by the tests and the PCD writer helper."""
    out = bytearray()
    for start in range(0, len(data), 32):
        block = data[start : start + 32]
        out.append(len(block) - 1)
        out += block
    return bytes(out)
