"""servoshark: protocol analyzer and bus sniffer for the UART/RS485 bus-servo protocol."""

__version__ = "0.1.0"
