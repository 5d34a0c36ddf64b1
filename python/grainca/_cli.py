"""What every Python front end (python -m grainca, its plot and fit) says on bad input: one
line `grainca: error: ...` and the executable's exit codes (README), so that a script or
a batch system reads them alike whichever front end it ran."""

from __future__ import annotations

import argparse
import sys

EXIT_DONE, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 3


def error(msg, code: int = EXIT_BAD_INPUT) -> int:
    print(f"grainca: error: {' '.join(str(msg).split())}", file=sys.stderr)
    return code


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, as the executable's (argparse's own is a usage block)
        sys.exit(error(f"{message} (see {self.prog} --help)"))
