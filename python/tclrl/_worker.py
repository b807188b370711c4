"""``python -m tclrl._worker SOCKET``: this interpreter as the worker process
of an isolated environment (``isolate=True``), started by the environment
itself, never by hand. The worker is the extension's own serve loop, so
an installed wheel needs no separate worker binary."""

import sys

from tclrl._core import serve_worker

if __name__ == "__main__":
    sys.exit(serve_worker(sys.argv[1:]))
