"""Children started as a terminal starts them, so that a Ctrl-C (SIGINT) reaches them.

A shell that starts the tests in the background (``pytest &``, as a CI script or a run beside a
load may) makes them ignore SIGINT, and a child inherits that: Python then never raises
``KeyboardInterrupt`` in it, and a test of what Ctrl-C does would see the child carry on. Pass
`default_sigint` as ``subprocess.Popen``'s ``preexec_fn``.
"""

import signal


def default_sigint() -> None:
    """SIGINT at its default in the child (Python then raises KeyboardInterrupt on it)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
