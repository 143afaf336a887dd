"""The run summary (CONTRACTS.md "Summary JSON") computed from a recorded MCAP log alone.

:func:`summarize` reads the log once (:func:`collect`, module :mod:`~cabletow.summary.load`) and
computes the figures from it (:func:`compute`, :mod:`~cabletow.summary.assemble`), subject by
subject: the run's configuration (:mod:`~cabletow.summary.scenario`), tracking and formation
(:mod:`~cabletow.summary.tracking`), separation, obstacles and cables
(:mod:`~cabletow.summary.cables`), the observers (:mod:`~cabletow.summary.observers`), the
process stack's timing, messages and faults (:mod:`~cabletow.summary.stack`).
:func:`format_table` (:mod:`~cabletow.summary.table`) renders the result. Keys are described
in docs/summary.md.

Times are sim time [s] (message ``utime``) unless called wall time (the recorder's receive
clock). Every figure that cannot be computed is ``None``; the output is JSON-serialisable.
"""

from cabletow.summary.assemble import LAUNCHER_KEYS, compute, known_keys, summarize
from cabletow.summary.cables import box_clearance_xy, cable_figures, segments_hit_box
from cabletow.summary.load import LogData, collect
from cabletow.summary.observers import observer_gains
from cabletow.summary.scenario import scenario_from_metadata
from cabletow.summary.stack import CPU_FIELDS, TIMING_FIELDS
from cabletow.summary.table import format_table
from cabletow.summary.tracking import offset_at, payload_goal_xy, roll_pitch_deg, tilt_deg, towing_phase

__all__ = [
    "CPU_FIELDS", "LAUNCHER_KEYS", "LogData", "TIMING_FIELDS", "box_clearance_xy", "cable_figures",
    "collect", "compute", "format_table", "known_keys", "observer_gains", "offset_at", "payload_goal_xy",
    "roll_pitch_deg", "scenario_from_metadata", "segments_hit_box", "summarize", "tilt_deg", "towing_phase",
]
