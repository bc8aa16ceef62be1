"""pacp_codec.untrusted: JSON nesting is measured outside strings, sizes are checked first, excerpts stay short."""

from __future__ import annotations

import pytest

from pacp_codec.errors import ConfigError
from pacp_codec.untrusted import EXCERPT_CHARS, excerpt, is_number, nesting_depth, parse_json


@pytest.mark.parametrize("text, depth", [
    (b"", 0), (b"3", 0), (b"[]", 1), (b'{"a": [1, {"b": []}]}', 4),
    (b'["[[[[", "\\"[[[", "\\\\"]', 1),  # brackets and escaped quotes inside strings do not count
    (b"[" * 50 + b"]" * 50, 50), (b"[" * 10, 10),
])
def test_nesting_depth_counts_brackets_outside_strings(text, depth):
    assert nesting_depth(text) == depth


def test_parse_json_checks_size_and_depth_before_parsing_and_keeps_messages_short():
    assert parse_json(b'{"a": [1, 2.5, "x"]}', "t") == {"a": [1, 2.5, "x"]}
    assert parse_json("[" * 32 + "]" * 32, "t") is not None
    for text, message in [("[" * 33 + "]" * 33, "t: JSON nested 33 deep, more than the 32 accepted"),
                          (b"\xff", "t: not UTF-8 text"), ("{", "t: not valid JSON"), ("[NaN]", "NaN is not a number"),
                          ("1" * 5000, "t: unreadable JSON"), (" " * 11, "t: 11 bytes of JSON, more than the 10")]:
        with pytest.raises(ConfigError, match=message) as info:
            parse_json(text, "t", max_bytes=10 if len(text) == 11 else 1 << 20)
        assert len(str(info.value)) < 120


def test_excerpt_and_is_number():
    assert excerpt("abc") == "'abc'" and excerpt(list(range(10**6))) == "[0, 1, 2, 3, 4, 5, ...]"
    assert len(excerpt("x" * 10**7)) == EXCERPT_CHARS and excerpt("x" * 10**7).endswith("...")
    nested: list = []
    for _ in range(100_000):
        nested = [nested]
    assert excerpt(nested) == "[[[[...]]]]" and excerpt(10**5000) == "<int too long to show>"
    laughs: list = ["lol"]
    for _ in range(9):
        laughs = [laughs] * 9  # 9**9 strings if expanded
    assert len(excerpt(laughs)) == EXCERPT_CHARS
    assert [is_number(v) for v in (1, 2.5, True, float("inf"), 10**400, "1", None)] == [True, True] + [False] * 5
