"""What the capture readers share: their error, the range of times, exact seconds to ns."""
from __future__ import annotations

import re
from decimal import ROUND_HALF_EVEN, Context, Decimal, InvalidOperation, localcontext


class CaptureError(Exception):
    """A capture cannot be read; str(e) is one line for the user, e.g. "capture.bin: no such file"."""


# Times are integer ns in the signed 64-bit range of pcapng, MCAP and most tools:
# 292 years either side of 0 (1677 to 2262 for times since 1970).
MIN_NS, MAX_NS = -(2**63), 2**63 - 1
OUT_OF_RANGE = "more than 2^63 ns (292 years) from 0"
# A plain decimal number, ASCII digits only: Decimal alone would also take "1_0", "nan" and other scripts' digits.
_SECONDS = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)


def seconds_to_ns(text: str) -> int:
    """Decimal seconds to integer ns, exactly (a float loses ns on epoch times), rounded half to even.

    ValueError, whose text is the reason, when `text` is not a number or its time is out of range.
    """
    if not _SECONDS.fullmatch(text):
        raise ValueError("not a number of seconds")
    try:
        seconds = Decimal(text)
    except InvalidOperation:  # an exponent too large even to hold
        raise ValueError(OUT_OF_RANGE) from None
    # Bound the magnitude before any arithmetic: 0.0001e999000 would make a million-digit integer.
    if seconds.is_zero() or seconds.adjusted() < -10:
        return 0  # below 0.1 ns
    if seconds.adjusted() > 10:
        raise ValueError(OUT_OF_RANGE)
    # With enough precision for every digit given, scaling and rounding are exact.
    with localcontext(Context(prec=len(seconds.as_tuple().digits) + 12)):
        return checked_ns(int(seconds.scaleb(9).to_integral_value(ROUND_HALF_EVEN)))


def checked_ns(t_ns: int) -> int:
    """`t_ns` itself, or ValueError(OUT_OF_RANGE) when it does not fit the 64-bit range."""
    if not MIN_NS <= t_ns <= MAX_NS:
        raise ValueError(OUT_OF_RANGE)
    return t_ns


def quoted(text: str, limit: int = 40) -> str:
    """repr() of a bad token for a message, shortened: a message stays one readable line."""
    return repr(text) if len(text) <= limit else repr(text[:limit]) + "..."
