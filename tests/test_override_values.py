"""``--set`` / ``--values`` literals: the direct conversion of plain numbers and booleans
(fpend/config/overrides.py, ``parse_value``) gives what TOML gives for them, value, type and bits."""

from __future__ import annotations

import random
import struct
import tomllib

import pytest

from fpend.config.overrides import _DECIMAL, parse_value


def _toml_value(text: str):
    """What ``--set`` gave before the direct conversion: a one-line TOML document, else the text."""
    try:
        parsed = tomllib.loads("v = " + text)
    except tomllib.TOMLDecodeError:
        return text
    return parsed["v"] if list(parsed) == ["v"] else text


def _same(a, b) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return struct.pack("<d", a) == struct.pack("<d", b)  # -0.0, inf and nan by their bits
    return a == b


EDGES = [
    "0", "-0", "+0", "0.0", "-0.0", "+0.0", "1", "-1", "+1", "10", "2.0", "1e3", "1E3", "1e-3", "-1.5e+07",
    "0.1", "0.2", "0.30000000000000004", "1.7976931348623157e308", "1e309", "-1e309", "5e-324", "2e-400",
    "123456789012345678", "-123456789012345678", "1234567890123456789", "12345678901234567890123",
    "123456789012345678.5", "9" * 40 + ".0", "0" * 3, "01", "00.5", "1.", ".5", "1e", "1e+", "1.e5", "1_000",
    "1_000.5", "0x1F", "0o17", "0b101", "inf", "+inf", "-inf", "nan", "-nan", "true", "false", "True",
    "FALSE", "tru", "yes", "1979-05-27", "07:32:00", "1979-05-27T07:32:00Z", "[1, 2]", "[0.1,0.2]",
    "{a = 1}", '"text"', "'text'", "spring", "", " ", "1 ", " 1", "1 # note", "1,2", "1.0.0", "--1",
    "+-1", "1e5.0", "١٢", "1\n", "\t2", "1e0001", "1.5E-0",
]


@pytest.mark.parametrize("text", EDGES)
def test_edge_literals_read_as_toml_reads_them(text):
    assert _same(parse_value(text), _toml_value(text))


def test_random_decimal_literals_read_as_toml_reads_them():
    rng = random.Random(20261218)
    seen_fast = 0
    for _ in range(20000):
        sign = rng.choice(["", "-", "+"])
        whole = rng.choice(["0", str(rng.randrange(1, 10 ** rng.randrange(1, 25)))])
        fraction = rng.choice(["", "." + str(rng.randrange(0, 10 ** rng.randrange(1, 20))).zfill(rng.randrange(1, 5))])
        exponent = rng.choice(["", f"e{rng.randrange(-330, 330)}", f"E+{rng.randrange(0, 400)}", f"e-{rng.randrange(0, 20)}"])
        text = sign + whole + fraction + exponent
        seen_fast += _DECIMAL.fullmatch(text) is not None
        assert _same(parse_value(text), _toml_value(text)), text
    assert seen_fast > 10000  # most of them took the direct conversion


def test_an_override_with_a_literal_tomllib_refuses_still_fails_alike():
    # more digits than Python converts: tomllib's ValueError, not a direct conversion
    with pytest.raises(ValueError):
        tomllib.loads("v = " + "1" * 5000)
    with pytest.raises(ValueError):
        parse_value("1" * 5000)
