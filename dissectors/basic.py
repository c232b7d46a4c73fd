"""Ping, read data, write data (sections 5, 21, 23; ERRATA 13, 15)."""
from typing import Any

from construct import BytesInteger, Construct, Struct, Switch, this

from .common import pair, u8
from .ids import Cmd
from .units import DATA_IDS, SIGNED_DATA_IDS


def _value() -> Construct:
    """The data value: length-2 bytes, signed for the int16_t data_ids (appendix B)."""
    size = this._.length - 2
    # plain int keys: construct's compiler writes Switch cases out with repr()
    signed = {int(k): BytesInteger(size, signed=True, swapped=True) for k in SIGNED_DATA_IDS}
    return "value" / Switch(this.data_id, signed, default=BytesInteger(size, swapped=True))


def _value_width(fields: dict[str, Any], length: int) -> str | None:
    """A read-data answer carries the data_id's own width (appendix A-B)."""
    data_id = fields.get("data_id")
    info = None if data_id is None else DATA_IDS.get(data_id)
    if info is None or length - 2 == info.size:
        return None
    return f"value is {length - 2} bytes; data_id {fields['data_id']} ({info.name}) is {info.size}"


def _data_length(fields: dict[str, Any]) -> int:
    info = DATA_IDS.get(fields["data_id"])
    return 2 + (info.size if info else 2)


SPECS = [
    *pair(Cmd.PING, "ping", "Ping", "5.2",
          Struct("servo_id" / u8), Struct("servo_id" / u8),
          response_type="fixed", response_section="5.3"),
    # ERRATA 13: the response echoes data_id; the value is 1, 2 or 4 (serial number) bytes.
    *pair(Cmd.READ_DATA, "read_data", "Read Data", "21.2",
          Struct("servo_id" / u8, "data_id" / u8),
          Struct("servo_id" / u8, "data_id" / u8, _value()),
          response_type="fixed", response_section="21.3",
          response_lengths=frozenset((3, 4, 6)), response_content_length=_data_length,
          response_check=_value_width),
    # ERRATA 15: length is 2+n, and the response is id, data_id, result.
    *pair(Cmd.WRITE_DATA, "write_data", "Customize Configuration Parameters", "23.2",
          Struct("servo_id" / u8, "data_id" / u8, _value()),
          Struct("servo_id" / u8, "data_id" / u8, "result" / u8),
          response_type="optional", response_section="23.3",
          request_lengths=frozenset((3, 4, 6)), content_length=_data_length),
]
