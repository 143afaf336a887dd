"""The log tools under one name (``from cabletow.mcaplog import tools``): info, recover, diff,
export and play, each in its own module; every one tolerates bad records (an undecodable message
is counted and skipped, a corrupt chunk loses only its own messages, a truncated file yields
everything before the cut)."""

from cabletow.mcaplog.diff import DiffResult, diff
from cabletow.mcaplog.export import ExportReport, export_json, export_lcmlog
from cabletow.mcaplog.info import format_info, info
from cabletow.mcaplog.lcm_json import field_descriptions, json_schema, to_dict
from cabletow.mcaplog.play import PlayReport, play
from cabletow.mcaplog.recover import RecoverReport, recover

__all__ = [
    "DiffResult", "ExportReport", "PlayReport", "RecoverReport", "diff", "export_json", "export_lcmlog",
    "field_descriptions", "format_info", "info", "json_schema", "play", "recover", "to_dict",
]
