"""Calls into OpenEXR's C++ core, whose complaints about a damaged file go straight to the process's stderr.

:func:`exr_call` captures those lines (file descriptor 2, where C++ writes) so that a front end's one
``error:`` line stays the only line, and turns them into the exception: a read OpenEXR complained about,
even one that returned, may hold zeros for its damaged chunks, so it is a failure. Standard library only.
"""
from __future__ import annotations

import os
import sys
import tempfile


class NativeError(RuntimeError):
    """OpenEXR reported a problem on stderr; the message is its first line."""


def exr_call(function, *args, **kwargs):
    """``function(*args, **kwargs)`` with the C++ stderr captured; raises :class:`NativeError` with what it said,
    or the function's own exception with that line appended."""
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to protect
        return function(*args, **kwargs)
    if sys.stderr is not None:
        sys.stderr.flush()
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            result, failure = function(*args, **kwargs), None
        except Exception as exc:  # the binding's bare RuntimeErrors, with the lines read below
            result, failure = None, exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        sink.seek(0)
        said = [line.strip() for line in sink.read().decode("utf-8", "replace").splitlines() if line.strip()]
    if failure is not None:
        if said:
            raise NativeError(f"{failure}: {said[0]}") from failure
        raise failure
    if said:
        raise NativeError(said[0])
    return result
