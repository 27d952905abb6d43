"""The ``nfmp`` command line: validate, train, predict, evaluate, replan, calibrate, reconstruct, fuse, demo,
benchmark, sweep, view (with ``view``) (+ generate, execute with ``sim``). :mod:`nfmp.cli.parser` holds the commands and their
arguments, :mod:`nfmp.cli.commands` their handlers; :func:`main` runs one and turns nfmp's errors into a message
and an exit status."""

from __future__ import annotations

import sys

from nfmp.cli.parser import build_parser
from nfmp.errors import OUT_OF_DISTRIBUTION_EXIT, NfmpError, OutOfDistributionError


def main(argv: list[str] | None = None) -> int:
    """Run the command of ``argv`` (default: the process's arguments); returns the exit status: 0, 2 for an error
    (said in one line), :data:`nfmp.errors.OUT_OF_DISTRIBUTION_EXIT` for a scene ``predict --strict`` refused."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except OutOfDistributionError as err:
        print(f"error: {err}", file=sys.stderr)
        return OUT_OF_DISTRIBUTION_EXIT
    except NfmpError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # unwritable or vanished paths: say which, without a traceback
        where = f"{err.filename}: " if err.filename else ""
        print(f"error: {where}{err.strerror or err}", file=sys.stderr)
        return 2


__all__ = ["build_parser", "main"]


if __name__ == "__main__":
    sys.exit(main())
