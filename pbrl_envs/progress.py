"""Progress on stderr: a bar on a terminal, plain lines in a log.

A tqdm bar redraws itself with a carriage return every refresh: in a log file that is not a terminal each
redraw stays, about 78 KB per 2k steps of a training run. So the bar is drawn only when stderr is a
terminal (:func:`bar_wanted`); ``rime-train`` and ``pbrl-bench run`` decide with this one function, and
print a line per feedback session or per finished cell where there is no bar.

Example:
    >>> import io
    >>> bar_wanted(True, io.StringIO()), bar_wanted(False)
    (False, False)
"""

from __future__ import annotations

import sys
from typing import TextIO


def bar_wanted(enabled: bool, stream: TextIO | None = None) -> bool:
    """Whether to draw a progress bar: asked for, and stderr (or ``stream``) is a terminal."""
    stream = sys.stderr if stream is None else stream
    return enabled and bool(getattr(stream, "isatty", lambda: False)())
