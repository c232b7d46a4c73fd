"""The packet envelope (section 3), each of its facts stated here and nowhere else::

    +-------+--------+--------+---------+-------------+----------+
    | 12 4C | cmd_id | length | [lo hi] | content ... | checksum |   command
    | 05 1C |        |        |         |             |          |   response
    +-------+--------+--------+---------+-------------+----------+

checksum = the sum of every byte before it, mod 256. A length byte of 0xFF is
followed by the real length as u16 little endian, the extended form for large
sync packets (ERRATA "Beyond the document"). Servo id 0xFF is every servo at once
(broadcast). The compiled core gets these as analyzer/_envelope.h, which
`c_header()` writes and a test holds to it.
"""
from __future__ import annotations

import struct

COMMAND, RESPONSE = "command", "response"  # a frame's kind, by its header
COMMAND_HEADER = b"\x12\x4c"
RESPONSE_HEADER = b"\x05\x1c"
HEADERS = {COMMAND: COMMAND_HEADER, RESPONSE: RESPONSE_HEADER}
KIND_OF = {COMMAND_HEADER[0]: COMMAND, RESPONSE_HEADER[0]: RESPONSE}  # a header's first byte -> the kind
HEAD = 4  # header, cmd_id, length: the bytes before the content
EXTENDED = 0xFF  # a length byte announcing a u16 length after it
EXTENDED_HEAD = HEAD + 2
OVERHEAD = HEAD + 1  # the bytes of a frame beyond its content (short form): head and checksum
MAX_SHORT_LENGTH = EXTENDED - 1  # the longest content a one-byte length gives
MAX_EXTENDED_LENGTH = 0xFFFF
BROADCAST = 0xFF  # the servo id of every servo
MODULUS = 256  # of the checksum


def checksum(data: bytes | bytearray | memoryview) -> int:
    """The checksum of the bytes before it."""
    total: int = sum(data)
    return total % MODULUS


def envelope(kind: str, cmd_id: int, content: bytes, *, extended: bool | None = None) -> bytes:
    """A whole frame around `content`; the extended length form when it is needed or asked for."""
    n = len(content)
    if extended or (extended is None and n >= EXTENDED):
        head = HEADERS[kind] + bytes((cmd_id, EXTENDED)) + struct.pack("<H", n)
    else:
        head = HEADERS[kind] + bytes((cmd_id, n))
    body = head + content
    return body + bytes((checksum(body),))


def c_header() -> str:
    """analyzer/_envelope.h: the facts the compiled core needs, as C."""
    return (
        "/* Written by dissectors/envelope.py c_header(); tests/test_envelope.py holds it to it. */\n"
        f"#define SS_COMMAND_0 0x{COMMAND_HEADER[0]:02X}\n#define SS_COMMAND_1 0x{COMMAND_HEADER[1]:02X}\n"
        f"#define SS_RESPONSE_0 0x{RESPONSE_HEADER[0]:02X}\n#define SS_RESPONSE_1 0x{RESPONSE_HEADER[1]:02X}\n"
        f"#define SS_HEAD {HEAD}\n#define SS_MODULUS {MODULUS}\n#define SS_OVERHEAD {OVERHEAD}\n"
        f"#define SS_BROADCAST 0x{BROADCAST:02X}\n"
    )
