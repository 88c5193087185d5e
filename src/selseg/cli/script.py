"""The entry point of the scripts in ``experiments/``: their input problems as one line."""

from __future__ import annotations

import sys
from collections.abc import Callable


def one_line_errors(run: Callable[[], None], prog: str) -> None:
    """Call ``run``; a ``SystemExit`` carrying a message (an input problem), or one of the errors
    that are the user's to fix (:func:`selseg.cli.common.user_errors`: a file that is not a
    checkpoint or graph, a bad argument...), becomes the line ``PROG: MESSAGE`` on stderr and
    exit status 2, instead of argparse's status 1 or a traceback."""
    from selseg.cli.common import user_errors

    try:
        run()
    except user_errors() as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        sys.exit(2)
    except SystemExit as stop:
        if isinstance(stop.code, str):
            print(f"{prog}: {stop.code}", file=sys.stderr)
            sys.exit(2)
        raise
