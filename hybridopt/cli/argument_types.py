"""The argument types the subcommands share: a count and a positive number, each refused with a message that
says what was expected.
"""

from __future__ import annotations

import argparse
import math

# what ``add_subparsers`` returns: each group of subcommands adds its parsers to it
Subcommands = argparse._SubParsersAction


def positive_int(text: str) -> int:
    """A count (argparse type): a check over zero samples would pass without checking anything."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {value}")
    return value


def port_number(text: str) -> int:
    """A TCP port to listen on (argparse type): 1 to 65535, named here rather than by the socket's traceback."""
    value = positive_int(text)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"expected a port from 1 to 65535, got {value}")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text}")
    return value


def fraction(text: str) -> float:
    value = positive_float(text)
    if value >= 1:
        raise argparse.ArgumentTypeError(f"expected a number between 0 and 1 (exclusive), got {text}")
    return value
