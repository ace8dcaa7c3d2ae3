"""The ``hmpnm`` command line: argument parsing, progress, exit codes — nothing else.

Exit status: 0 success, 1 a run failed, 2 bad input (one line on stderr, no
traceback, nothing written), 3 a result outside the model's validity (outputs
kept, the reasons on stderr and in summary.json), 10 + k a sweep in which k
cases failed (k capped at 99), 130 / 143 interrupted, 141 output pipe closed.
"""

from __future__ import annotations

import errno
import os
import sys
import unicodedata
from collections.abc import Sequence

from ..errors import CaseError, HmpnmError
from .options import (
    EXIT_BROKEN_PIPE,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    EXIT_USAGE,
    UsageError,
)
from .parser import build_parser

#: OSErrors that are the machine's, not hmpnm's: out of space or quota, no
#: permission, a read-only or failing file system, too many open files.
ENVIRONMENT_ERRNOS = frozenset(
    (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EACCES, errno.EPERM, errno.EROFS,
     errno.EIO, errno.EMFILE, errno.ENFILE, errno.ENOMEM)
)  # fmt: skip


def one_line(text: str) -> str:
    """``text`` with its line breaks and other control characters escaped (``\\n``), so a
    message quoting a path or value the user gave stays one line."""
    return "".join(
        repr(ch)[1:-1] if unicodedata.category(ch) in ("Cc", "Zl", "Zp") else ch for ch in text
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hmpnm`` command; returns the exit status."""
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args))
    except UsageError as exc:
        print(one_line(f"{exc} (see 'hmpnm --help')"), file=sys.stderr)
        return EXIT_USAGE
    except CaseError as exc:
        print(one_line(f"hmpnm: error: {exc}"), file=sys.stderr)
        return EXIT_USAGE
    except HmpnmError as exc:
        print(one_line(f"hmpnm: error: {type(exc).__name__}: {exc}"), file=sys.stderr)
        return EXIT_FAILED
    except MemoryError:
        print("hmpnm: error: out of memory", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("hmpnm: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader of our output went away (``| head``): stop quietly.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except OSError as exc:  # the machine's fault (full disk, no permission): one line
        if exc.errno not in ENVIRONMENT_ERRNOS:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"hmpnm: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_FAILED


def entry() -> None:
    """The ``hmpnm`` executable: :func:`main`, then exit.  After an interruption
    (130 / 143) every row and file is already written and the workers are gone, so
    the process ends at once instead of spending up to a second tearing down the
    interpreter (numba, pandas, matplotlib): a stopped sweep is gone within 2 s."""
    code = main()
    if code in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


__all__ = ["build_parser", "entry", "main"]
