"""Numbers as a user writes them in an option: ASCII digits, read exactly.

int() and float() also read other scripts' digits ('١'), '1_000', ' 1', 'nan' and
'inf'; an option takes none of them. Decimal reads any length of writing exactly,
so a bound is checked before the value becomes a float (which would be infinity)
or an int (which could be too long to print).
"""
from __future__ import annotations

import re
from decimal import Decimal, InvalidOperation

WHOLE = re.compile(r"-?[0-9]+")
REAL = re.compile(r"-?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")
TIME_UNITS_NS = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}
_TIME = re.compile(r"(.*?)\s*(s|ms|us|ns)?")


def exact(text: str, grammar: re.Pattern[str] = REAL) -> Decimal | None:
    """`text` as a number when it is one in `grammar`, else None."""
    if not grammar.fullmatch(text):
        return None
    try:
        return Decimal(text)
    except InvalidOperation:  # an exponent beyond what Decimal holds (more than 18 digits)
        return None


def time_ns(text: str, unit: str = "ms") -> Decimal | None:
    """A time such as 20ms, 500us, 0.02s or 100ns, in ns; a bare number is in `unit`."""
    m = _TIME.fullmatch(text.strip())
    value = None if m is None else exact(m[1])
    return None if value is None or m is None else value * TIME_UNITS_NS[m[2] or unit]
