"""What every command line here shares: one-line usage errors and the udp:HOST:PORT argument."""

from __future__ import annotations

import argparse
from typing import NoReturn


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line `prog: error: ...` and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def parse_udp(text: str) -> tuple[str, int]:
    """'udp:HOST:PORT' (or 'HOST:PORT') -> (host, port)."""
    body = text[4:] if text.startswith("udp:") else text
    host, sep, port = body.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected udp:HOST:PORT, got {text!r}")
    return host, int(port)
