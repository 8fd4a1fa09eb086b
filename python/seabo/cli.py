"""The ``seabo`` console script: the Rust command line (``seabo annotate|convert|info``)."""

from __future__ import annotations

import sys


def main(argv=None) -> int:
    """Runs ``seabo`` with ``argv`` (default ``sys.argv``) and exits with its code."""
    from seabo import _core

    args = list(sys.argv if argv is None else ["seabo", *argv])
    args[0] = "seabo"
    code = _core._cli_main(args)
    if argv is None:
        sys.exit(code)
    return code


if __name__ == "__main__":
    main()
