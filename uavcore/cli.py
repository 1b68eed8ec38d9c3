"""Shared CLI plumbing: user errors become one line on stderr and a non-zero exit."""

from __future__ import annotations

import sys
from collections.abc import Callable

from uavcore.schema import ConfigError

EXIT_USAGE = 2
"""Exit status for user errors: bad arguments, bad config files (argparse uses 2 too)."""


def run_cli(main: Callable[[], int], prog: str) -> int:
    """Run ``main``; a ConfigError prints ``prog: error: <message>`` and returns EXIT_USAGE.

    KeyboardInterrupt returns 130 quietly (the shell's convention for SIGINT).
    """
    try:
        return main()
    except ConfigError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
