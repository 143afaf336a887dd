"""Parameters, one system for all of them: each declared once beside the code that uses it
(:mod:`.declare`), named by dotted path (:mod:`.tree`), set from text (:mod:`.text`) and listed
in the reference (:mod:`.reference`, ``cabletow params``)."""

from cabletow.params.declare import UNITLESS, check, is_group, param, parameters, violation
from cabletow.params.text import ParamError, apply_sets, parse_bool, parse_pairs, parse_value
from cabletow.params.tree import field_of, from_dict, get, leaves, paths, replace, to_dict, tunable

__all__ = ["UNITLESS", "check", "is_group", "param", "parameters", "violation", "ParamError",
           "apply_sets", "parse_bool", "parse_pairs", "parse_value", "field_of", "from_dict", "get",
           "leaves", "paths", "replace", "to_dict", "tunable"]
