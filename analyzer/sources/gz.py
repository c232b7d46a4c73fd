"""gzip around a capture of any format: found by its magic, not its name, and decompressed as it is read.

A gzip stream cut short (a copy or a download that stopped) gives the bytes up to the
cut, with a warning, as a capture cut short does; broken compressed data is an error.
"""
from __future__ import annotations

import gzip
import io
import zlib
from collections.abc import Callable
from typing import TYPE_CHECKING, BinaryIO

from analyzer.sources.common import CaptureError

if TYPE_CHECKING:
    from _typeshed import WriteableBuffer

MAGIC = b"\x1f\x8b\x08"  # the gzip magic and deflate, its one compression method


# Other compressors, by their magic: what they write would be read as noise, so each is named instead.
OTHERS = ((b"\xfd7zXZ\x00", "xz", "xz -d"), (b"\x28\xb5\x2f\xfd", "zstd", "zstd -d"),
          (b"\x04\x22\x4d\x18", "lz4", "lz4 -d"), (b"PK\x03\x04", "zip", "unzip"),
          (b"7z\xbc\xaf\x27\x1c", "7z", "7z x"))
BZIP2_BLOCKS = (b"1AY&SY", b"\x17rE8P\x90")  # a bzip2 file's first block, or its end when it holds nothing


def sniff(head: bytes) -> bool:
    return head[:3] == MAGIC


def other_compression(head: bytes) -> str | None:
    """Why `head` cannot be read when another compressor made it, else None."""
    found = next(((name, tool) for magic, name, tool in OTHERS if head.startswith(magic)), None)
    if found is None and head[:3] == b"BZh" and head[3:4].isdigit() and head[4:10] in BZIP2_BLOCKS:
        found = ("bzip2", "bunzip2")
    if found is None:
        return None
    name, tool = found
    return f"compressed with {name}, which is not read: decompress it first ({tool}), or compress it with gzip"


def opened(stream: BinaryIO, warn: Callable[[str], None], name: str, size: int) -> BinaryIO:
    """The decompressed bytes of `stream`, a gzip file, read `size` bytes at a time; closing it closes `stream`."""
    return io.BufferedReader(_Gunzipped(stream, warn, name), size)


class _Available:
    """A stream whose read(n) gives what there is, up to n bytes: gzip reads 8 KiB at a time, which
    on a pipe would wait for 8 KiB to come."""

    def __init__(self, stream: BinaryIO) -> None:
        self._read: Callable[[int], bytes] = getattr(stream, "read1", stream.read)

    def read(self, n: int, /) -> bytes:
        return self._read(n)

    def seek(self, n: int, /) -> object:
        raise io.UnsupportedOperation("read once, from the start")  # gzip seeks only to go back


class _Gunzipped(io.RawIOBase):
    def __init__(self, stream: BinaryIO, warn: Callable[[str], None], name: str) -> None:
        self._stream = stream
        self._gzip = gzip.GzipFile(fileobj=_Available(stream), mode="rb")
        self._warn = warn
        self._name = name
        self._given = 0  # decompressed bytes so far
        self._cut = False

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: WriteableBuffer) -> int:
        if self._cut:
            return 0
        out = memoryview(buffer).cast("B")
        try:
            data = self._gzip.read1(len(out))
        except EOFError:
            self._cut = True
            self._warn(f"{self._name}: the gzip data is cut off after {self._given} bytes decompressed; "
                       f"decoded up to the cut")
            return 0
        except (gzip.BadGzipFile, zlib.error) as e:
            raise CaptureError(f"{self._name}: the gzip data is broken after {self._given} bytes "
                               f"decompressed ({e})") from None
        out[: len(data)] = data
        self._given += len(data)
        return len(data)

    def close(self) -> None:
        super().close()
        self._gzip.close()
        self._stream.close()
