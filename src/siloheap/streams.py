"""Standard output reserved for the result: what C libraries print kept off it.

Triangle (the mesher) and SuperLU write with C's printf, past Python's ``sys.stdout``;
a command's standard output is its result (``--json``). :func:`captured_stdout` sends file
descriptor 1 to a temporary file while a block runs and hands back what was written, so
that the caller can put it in its one-line error or drop it.
"""

import contextlib
import os
import sys
import tempfile

__all__ = ["captured_stdout"]


def _flush_c_streams():
    """fflush(NULL): write out the C library's buffered output (a pipe's is flushed only when full)."""
    import ctypes

    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


@contextlib.contextmanager
def captured_stdout():
    """Send the process's file descriptor 1 to a temporary file while the block runs.

    Triangle writes its messages with C's printf, past Python's ``sys.stdout``; standard
    output is reserved for the command's result (``--json``). Yields a list that holds,
    once the block has run, the text written.
    """
    said = []
    fd = 1  # C's stdout, whatever sys.stdout is
    try:
        saved = os.dup(fd)
    except OSError:  # descriptor 1 closed: nothing can reach it
        yield said
        return
    with tempfile.TemporaryFile() as sink:
        if sys.stdout is not None:
            try:
                sys.stdout.flush()
            except (OSError, ValueError):
                pass
        os.dup2(sink.fileno(), fd)
        try:
            yield said
        finally:
            _flush_c_streams()  # printf's buffer, before it can reach the real standard output
            os.dup2(saved, fd)
            os.close(saved)
            sink.seek(0)
            said.append(sink.read().decode("utf-8", "replace"))
