"""CPU profiles of a running process, for finding where a tick's time goes.

With ``CABLETOW_PROFILE_DIR`` set, :func:`profiled` runs its block under :mod:`cProfile`
with the process's CPU clock as the timer (so time spent waiting for messages does not
count) and writes ``<dir>/<name>.prof`` when the block ends; read it with :mod:`pstats`
(``python -m pstats FILE``) or snakeviz. cProfile roughly doubles the cost of Python calls,
so compare shares within one profile, not times against a run without it.
"""

from __future__ import annotations

import contextlib
import cProfile
import os
import pathlib
import time
from typing import Iterator

PROFILE_DIR_ENV = "CABLETOW_PROFILE_DIR"


@contextlib.contextmanager
def profiled(name: str) -> Iterator[None]:
    directory = os.environ.get(PROFILE_DIR_ENV)
    if not directory:
        yield
        return
    profile = cProfile.Profile(time.process_time)
    profile.enable()
    try:
        yield
    finally:
        profile.disable()
        path = pathlib.Path(directory)
        path.mkdir(parents=True, exist_ok=True)
        profile.dump_stats(str(path / f"{name}.prof"))
