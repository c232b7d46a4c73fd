"""Pseudo-terminals for the virtual bus, and symlinks to them (like socat's `link=`).

A program opens the slave side by its path (`/dev/pts/N`); the bus keeps the
master side. The bus also keeps a slave fd of its own open, so a client that
closes and opens the port again does not hang the pty up. The slave is put in
raw mode at once: no echo, no CR/LF mapping, no signal or flow-control
characters, so 0x03, 0x0d, 0x11 and 0x13 pass unchanged whatever the client
sets (pyserial sets raw mode too when it opens a port).
"""
from __future__ import annotations

import os
import termios
from pathlib import Path

_IFLAG_OFF = (termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP | termios.INLCR
              | termios.IGNCR | termios.ICRNL | termios.IXON | termios.IXOFF | termios.INPCK)
_LFLAG_OFF = termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN
IFLAG, OFLAG, CFLAG, LFLAG, ISPEED, OSPEED, CC = range(7)


class LinkError(Exception):
    """A symlink cannot be made; str() is one line for the user."""


def make_raw(fd: int, baud: int | None = None) -> None:
    """cfmakeraw, and the nominal line rate when termios has a constant for it."""
    attrs = termios.tcgetattr(fd)
    attrs[IFLAG] &= ~_IFLAG_OFF
    attrs[OFLAG] &= ~termios.OPOST
    attrs[LFLAG] &= ~_LFLAG_OFF
    attrs[CFLAG] = (attrs[CFLAG] & ~(termios.CSIZE | termios.PARENB | termios.CSTOPB)) | termios.CS8 | termios.CREAD
    attrs[CC][termios.VMIN] = 1
    attrs[CC][termios.VTIME] = 0
    speed = getattr(termios, f"B{baud}", None) if baud else None
    if speed is not None:
        attrs[ISPEED] = attrs[OSPEED] = speed
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


class Pty:
    def __init__(self, baud: int | None = None):
        self.master_fd, self.slave_fd = os.openpty()
        try:
            make_raw(self.slave_fd, baud)
            self.path = os.ttyname(self.slave_fd)
            os.set_blocking(self.master_fd, False)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        for name in ("master_fd", "slave_fd"):
            fd = getattr(self, name)
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
                setattr(self, name, -1)


def check_link(path: str) -> None:
    """Raise LinkError when a symlink cannot be made at `path` (before any pty exists)."""
    p = Path(path)
    if p.is_symlink():
        if p.exists():  # it leads somewhere: most likely another bus that is still running
            raise LinkError(f"{path}: is a link to {os.readlink(path)}, which is in use; remove it first")
        return  # a stale link from an earlier run is replaced
    if p.exists():
        kind = "a directory" if p.is_dir() else "a file"
        raise LinkError(f"{path}: is {kind}, not a symlink; not replacing it")
    if not p.parent.is_dir():
        raise LinkError(f"{path}: no such directory {str(p.parent)!r}")


class Link:
    """A symlink `path` -> `target`, removed again by `remove` if it still points there."""

    def __init__(self, path: str, target: str):
        check_link(path)
        p = Path(path)
        if p.is_symlink():
            p.unlink()
        try:
            p.symlink_to(target)
        except OSError as e:
            raise LinkError(f"{path}: cannot make a symlink: {e.strerror}") from None
        self.path, self.target = path, target

    def remove(self) -> None:
        p = Path(self.path)
        try:
            if p.is_symlink() and os.readlink(p) == self.target:
                p.unlink()
        except OSError:
            pass
