"""The pure-Python LZF decoder."""

import pytest

from models.errors import InvalidInput
from models.io.lzf import lzf_compress_literal, lzf_decompress


def test_lzf_literal_stream_round_trips():
    data = bytes(range(256)) * 3 + b"tail"
    assert lzf_decompress(lzf_compress_literal(data), len(data)) == data


def test_lzf_overlapping_back_reference_repeats_the_pattern():
    # literal "abc", then a back-reference of length 6 at distance 3 -> "abcabcabc"
    stream = bytes([2]) + b"abc" + bytes([(4 << 5) | 0, 2])
    assert lzf_decompress(stream, 9) == b"abcabcabc"


def test_lzf_long_back_reference_uses_the_extra_length_byte():
    # literal "xy", then length 7 + 3 + 2 = 12 at distance 2 -> "xy" * 7
    stream = bytes([1]) + b"xy" + bytes([(7 << 5) | 0, 3, 1])
    assert lzf_decompress(stream, 14) == b"xy" * 7


def test_lzf_reference_before_the_start_is_corrupt():
    with pytest.raises(InvalidInput) as err:
        lzf_decompress(bytes([(1 << 5) | 0, 10]), 3)
    assert err.value.code == "corrupt_file"


def test_lzf_wrong_expected_size_is_corrupt():
    with pytest.raises(InvalidInput) as err:
        lzf_decompress(lzf_compress_literal(b"hello"), 9)
    assert err.value.code == "corrupt_file"


def test_lzf_stream_cut_inside_a_token_is_corrupt():
    with pytest.raises(InvalidInput) as err:
        lzf_decompress(bytes([2]) + b"abc" + bytes([(7 << 5) | 0]), 20)
    assert err.value.code == "corrupt_file"
