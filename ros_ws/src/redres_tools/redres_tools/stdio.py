"""Keep a command's stdout for its own output: C-level noise (Fast DDS writes its log, e.g.
"RTPS_TRANSPORT_SHM Error ... open_and_lock_file failed", to file descriptor 1) goes to
stderr while a ROS participant lives in this process.

    with real_stdout() as out:
        ... rclpy work ...
        print(result, file=out)
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import TextIO


@contextlib.contextmanager
def real_stdout() -> Iterator[TextIO]:
    """Point fd 1 at stderr for the block; yield a text stream on the original stdout."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):  # no real fd 1 (e.g. captured in tests)
        yield sys.stdout
        return
    out = os.fdopen(os.dup(saved), "w", buffering=1, encoding="utf-8", errors="replace")
    try:
        os.dup2(2, 1)
        yield out
    finally:
        with contextlib.suppress(Exception):
            out.flush()
        with contextlib.suppress(Exception):
            sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        with contextlib.suppress(Exception):
            out.close()
