"""``python -m harness``: see :mod:`harness.cli`."""

import os
import sys

from harness.cli import main

if __name__ == "__main__":
    try:
        code = main()
        sys.stdout.flush()  # (a closed pipe shows here, not at interpreter exit)
    except BrokenPipeError:
        # the reader went away (`python -m harness list | head`): stop quietly, as a Unix tool
        # does; stdout goes to devnull so that the interpreter's final flush does not fail too
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        code = 1
    sys.exit(code)
