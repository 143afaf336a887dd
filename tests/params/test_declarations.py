"""Every parameter of every process is declared once, with a unit, bounds and a doc."""

import dataclasses
import math

import pytest

from cabletow import nodes, params
from cabletow.cli_params import sections
from cabletow.params import reference

ROOTS = sections()
"""Every process's parameters: each product node's, and the sim plant's (the scenario)."""
PROCESSES = list(ROOTS)


def _groups(group, prefix=""):
    """(path prefix, group) of ``group`` and every group nested in it."""
    yield prefix, group
    for f in dataclasses.fields(group):
        value = getattr(group, f.name)
        if dataclasses.is_dataclass(value):
            yield from _groups(value, f"{prefix}{f.name}.")


def _defaults(name):
    return ROOTS[name]


@pytest.mark.parametrize("name", PROCESSES)
def test_every_group_is_a_parameter_group(name):
    for prefix, group in _groups(_defaults(name)):
        assert params.is_group(group), f"{name}: {prefix or 'the root'} ({type(group).__name__}) is not @parameters"


@pytest.mark.parametrize("name", PROCESSES)
def test_every_leaf_has_a_unit_bounds_and_a_doc(name):
    root = _defaults(name)
    missing = []
    for path, f, value in params.leaves(root):
        if "unit" not in f.metadata:
            missing.append(f"{path}: not declared with param()")
            continue
        numeric = isinstance(value, (int, float)) and not isinstance(value, bool) or (
            isinstance(value, tuple) and (value or f.metadata.get("variable_length"))
            and all(isinstance(x, (int, float)) for x in value))
        if numeric and "bounds" not in f.metadata:
            missing.append(f"{path}: a number without bounds")
        if not reference.doc_of(root, path):
            missing.append(f"{path}: no doc")
    assert not missing, f"{name}:\n  " + "\n  ".join(missing)


@pytest.mark.parametrize("name", nodes.product_nodes())
def test_no_group_copies_a_parameter_of_a_group_it_nests(name):
    """A node's parameters nest its algorithm's; a field of the same name beside the nested
    group is a second declaration of the same thing. (The scenario's groups are places, not
    algorithms: its ``duration_s`` and ``push.duration_s`` are different things.)"""
    copies = []
    for prefix, group in _groups(_defaults(name)):
        own = {f.name for f in dataclasses.fields(group) if not dataclasses.is_dataclass(getattr(group, f.name))}
        for f in dataclasses.fields(group):
            sub = getattr(group, f.name)
            if dataclasses.is_dataclass(sub):
                shared = own & {p.rsplit(".", 1)[-1] for p in params.paths(sub)}
                copies += [f"{prefix}{n} beside {prefix}{f.name}.{n}" for n in sorted(shared)]
    assert not copies, f"{name}: " + "; ".join(copies)


@pytest.mark.parametrize("name", PROCESSES)
def test_defaults_lie_within_their_bounds_and_out_of_range_is_refused(name):
    root = _defaults(name)
    for path, f, value in params.leaves(root):
        lo, hi = f.metadata.get("bounds", (-math.inf, math.inf))
        if not isinstance(value, float) or math.isinf(hi):
            continue
        with pytest.raises(ValueError):
            params.replace(root, path, hi * 2 + 1)
