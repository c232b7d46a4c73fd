"""`servoshark ports`: the serial ports of this machine, with their description and hardware id."""
from __future__ import annotations

import argparse


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "ports",
        help="list serial ports",
        description="List the serial ports pyserial finds: device, description, hardware id\n"
        "(USB VID:PID and serial number for USB adapters), one a line.",
        epilog="No hardware? 'servoshark sim' makes a virtual bus of pseudo-terminals.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.set_defaults(func=_do_ports)


def _do_ports(args: argparse.Namespace) -> int:
    from serial.tools import list_ports

    ports = sorted(list_ports.comports(), key=lambda port: port.device)
    if not ports:
        print("no serial ports found (for a virtual bus with no hardware: servoshark sim)")
        return 0
    width = max(len(port.device) for port in ports)
    desc = max(len(port.description or "") for port in ports)
    for port in ports:
        print(f"{port.device:<{width}}  {port.description or 'n/a':<{desc}}  {port.hwid or 'n/a'}".rstrip())
    return 0
