"""Lockstep runs are the same run twice only if no step depends on what happened to arrive.

An input a node waits for (``period_s``) is there by rule. An event input (never waited for)
published by another control process is there by rule only if the step uses it from before its
own tick: the producer may still be stepping at this one.
"""

import pytest

from cabletow import nodes
from cabletow.launcher.stack import node_outputs


PROCESSES = nodes.CONTROL_PROCESSES + tuple(nodes.INTERFACE_PROCESSES.values())


@pytest.mark.parametrize("name", PROCESSES)
def test_event_inputs_from_other_control_processes_are_used_from_before_the_step(name: str) -> None:
    from_others = {c for other in PROCESSES if other != name for c in node_outputs(other)}
    node = nodes.build(name)
    racy = [i.channel for i in node.inputs
            if i.period_s is None and i.channel in from_others and not i.before_step]
    assert racy == []
    assert any(i.channel in from_others for i in node.inputs)  # the check has something to check
