"""Live parameter tuning over PARAM_REQUEST / PARAM_RESPONSE (MIT Cheetah style)."""

import lcm

from cabletow import msgs
from tests.runtime.toy_nodes import FilterParams, ToyFilter
from cabletow.runtime.runner import LcmRunner
from cabletow.runtime import wire


def ask(dut: LcmRunner, action: int, name: str = "", value: float = 0.0, process: str = "toy_filter"):
    replies: list[msgs.param_response_t] = []
    dut.lc.subscribe("PARAM_RESPONSE", lambda c, d: replies.append(msgs.param_response_t.decode(d)))
    req = msgs.param_request_t()
    req.seq, req.process, req.action, req.name, req.value = 7, process, action, name, value
    dut.lc.publish("PARAM_REQUEST", wire.encode(req))
    while dut.lc.handle_timeout(0) > 0:
        pass
    return replies


def test_list_get_and_set_a_tunable() -> None:
    dut = LcmRunner(ToyFilter(FilterParams(alpha=0.2)), lc=lcm.LCM("memq://"))
    (listing,) = ask(dut, 0)
    assert listing.ok and list(listing.names) == ["alpha"] and list(listing.values) == [0.2]
    assert (list(listing.min_values), list(listing.max_values)) == ([0.0], [1.0])
    (reply,) = ask(dut, 2, "alpha", 0.7)
    assert reply.ok and reply.seq == 7 and dut.node.params.alpha == 0.7


def test_out_of_bounds_and_unknown_parameters_are_refused_and_nothing_changes() -> None:
    dut = LcmRunner(ToyFilter(FilterParams(alpha=0.2)), lc=lcm.LCM("memq://"))
    (reply,) = ask(dut, 2, "alpha", 3.0)
    assert not reply.ok and "outside" in reply.error
    (reply,) = ask(dut, 1, "period_s")
    assert not reply.ok and "not tunable" in reply.error
    assert dut.node.params.alpha == 0.2
    assert ask(dut, 0, process="someone_else") == []
