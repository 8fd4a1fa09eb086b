"""The ``seabo`` console script: the Rust command line (``seabo annotate|convert|info``)."""

from __future__ import annotations

import sys


def main(argv=None) -> int:
    """Runs ``seabo`` with ``argv`` (default ``sys.argv``) and exits with its code.

    Called with ``argv`` (in-process), it returns the exit code, and Ctrl-C raises
    ``KeyboardInterrupt`` (the command has removed its partial output by then). As the console
    script (``argv=None``), a process of its own, it handles Ctrl-C as the Rust binary does
    (exit code 130)."""
    from seabo import _core

    args = list(sys.argv if argv is None else ["seabo", *argv])
    args[0] = "seabo"
    if argv is None:
        sys.exit(_core._cli_main(args, standalone=True))
    return _core._cli_main(args)


if __name__ == "__main__":
    main()
