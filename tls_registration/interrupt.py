"""The interrupt a stop signal raises where the work may be cut short (a node's callback, `run`'s loop)."""


class StopInterrupt(KeyboardInterrupt):
    """A KeyboardInterrupt raised by our own stop-signal handlers.

    A subclass, not KeyboardInterrupt itself: CPython marks a KeyboardInterrupt *of exactly that type* that
    leaves code run from a string (``exec(str)``: rosbags builds its (de)serializers so) as unhandled, and a
    process so marked kills itself with SIGINT when it exits (exit code -2, no traceback), even after the
    exception was caught and the program ended normally. Code that treats KeyboardInterrupt specially
    still sees one."""
