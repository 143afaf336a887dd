"""unitree_link: the A1's motors through its own low-level protocol (legged SDK 3.2 over UDP).

* In: ``UNITREE_UDP_RX``, the LowState datagrams the shell (:mod:`cabletow.shells.unitree_link`) read
  from the robot's motion controller since the last step; ``LOW_CMD`` from the WBC, the one of
  the WBC's previous tick (``lag``: the WBC computes it from the LOW_STATE this node publishes,
  so in lockstep each command leaves one tick after the state it answers, as it does on the
  robot, where the command of a loop iteration is sent after its state was read).
* Out: ``LOW_STATE`` from the newest valid LowState, stamped with the step time;
  ``UNITREE_UDP_TX``, the one LowCmd datagram of the step (the shell sends it to the robot);
  FAULT_EVENT when the motors go to damping and when commands take over again.
* A LowState with a bad size, level or CRC, or with implausible values (the LOW_STATE bounds of
  :mod:`cabletow.runtime.plausibility`, foot forces aside: they depend on the calibration), is
  counted and dropped.
* Every command passes :class:`~cabletow.unitree.safety.MotorSafety`: limits, damping when
  LOW_CMD is stale or missing, a ramp when commands (re)start. The LowCmd's ``reserve`` word
  carries the tick of the LowState it answers.
* Both datagram channels are in the log, so a replay re-runs the conversions and the safety.
"""

from __future__ import annotations

import collections

from cabletow import codec, msgs
from cabletow.codec import pack_datagrams, split_datagrams
from cabletow.nodes.events import FAULT_EVENT, FallbackEvents
from cabletow.nodes.quadruped_wbc import QuadrupedWbcNodeParams
from cabletow.params import param, parameters
from cabletow.runtime import plausibility
from cabletow.runtime.node import Inbox, Input, Node, Outputs
from cabletow.types import LowState
from cabletow.unitree import protocol as P
from cabletow.unitree.convert import low_state_from_sdk, sdk_from_low_command
from cabletow.unitree.safety import DAMPING, START, MotorSafety, MotorSafetyParams, damping

LOW_CMD, LOW_STATE = "LOW_CMD", "LOW_STATE"
RX, TX = "UNITREE_UDP_RX", "UNITREE_UDP_TX"


@parameters
class UnitreeLinkNodeParams:
    period_s: float = param(0.002, "s", (1e-4, 0.1))
    """Step period = the A1's low-level control rate (500 Hz)."""
    wbc_period_s: float = param(QuadrupedWbcNodeParams.period_s, "s", (1e-4, 0.1))
    """The WBC's period: lockstep waits for the LOW_CMD of its previous tick."""
    foot_force_n_per_count: float = param(1.0, "N", (1e-3, 100.0))
    """Foot sensor scale, newtons per count: the SDK reports raw counts; calibrate on the robot
    by standing it on a scale (the sim plant's emulator sends newtons, 1 count = 1 N)."""
    safety: MotorSafetyParams = MotorSafetyParams()
    """Limits, damping and ramp at the motors."""


class UnitreeLinkNode(Node):
    name = "unitree_link"
    outputs = (LOW_STATE, TX, FAULT_EVENT)

    def __init__(self, params: UnitreeLinkNodeParams = UnitreeLinkNodeParams()):
        super().__init__()
        self.params = params
        self.period_s = params.period_s
        self.inputs = (
            Input(LOW_CMD, params.safety.command_timeout_s, period_s=params.wbc_period_s, lag=True),
            Input(RX, 1.0, history=True),
        )
        self.safety = MotorSafety(params.safety)
        self.events = FallbackEvents(self.name)
        self.counts: collections.Counter = collections.Counter()
        self.state: LowState | None = None
        self.state_tick = 0
        self.state_t = -1.0
        self.now = 0.0
        self.shell_counts: dict[str, int] = {}
        """The shell's own figures (time-outs, send errors, datagrams from elsewhere), for STATUS."""

    def step(self, t: float, inbox: Inbox) -> Outputs:
        out: dict[str, list] = collections.defaultdict(list)
        self.now = t
        received, low_state = self._newest_state(t, inbox)
        if received is not None:
            self.state, self.state_t = received, t
        cmd_msg = inbox.get(LOW_CMD)
        cmd = codec.low_cmd_from_msg(cmd_msg) if cmd_msg is not None else None
        fresh = self.state is not None and t - self.state_t <= self.params.safety.command_timeout_s + 1e-9
        sent = self.safety.command(t, cmd, self.state.q if fresh else None)  # no pose to ramp from: damping
        damped = self.safety.mode == DAMPING
        if low_state is not None:
            low_state.motor_mode = int(damped or self.safety.mode == START)
            out[LOW_STATE].append(low_state)
        out[TX].append(pack_datagrams([sdk_from_low_command(sent, self.state_tick).pack()]))
        detail = (f"no valid LOW_CMD within {self.params.safety.command_timeout_s:g} s" if damped
                  else "LOW_CMD again")
        out[FAULT_EVENT].extend(self.events.update(t, "damping" if damped else "", detail))
        self.fallback = "damping" if damped else ""
        self.counts["tx_datagrams"] += 1
        return dict(out)

    def _newest_state(self, t: float, inbox: Inbox) -> tuple[LowState | None, msgs.low_state_t | None]:
        """The newest valid LowState received, and it as LOW_STATE."""
        newest, newest_msg = None, None
        for batch in inbox.all(RX):
            for data in split_datagrams(batch):
                self.counts["rx_datagrams"] += 1
                try:
                    sdk = P.LowState.unpack(data)
                except P.ProtocolError:
                    self.counts["rejected_malformed"] += 1
                    continue
                state = low_state_from_sdk(sdk, t, self.params.foot_force_n_per_count)
                msg = codec.low_state_to_msg(state)
                # foot forces are judged after calibration, not here: with a wrong scale every
                # state would be refused and the scale could not be read off LOW_STATE
                if plausibility.violation(msg, ignore=("foot_force",)) is not None:
                    self.counts["rejected_implausible"] += 1
                    continue
                newest, newest_msg, self.state_tick = state, msg, sdk.tick_us
        return newest, newest_msg

    def safe_output(self, t: float, reason: str) -> Outputs:
        """Damping, sent to the motors (nothing else is trustworthy after a failed step); the
        next good command ramps in."""
        self.safety.force_damping()
        return {TX: [pack_datagrams([sdk_from_low_command(damping(t, self.params.safety), self.state_tick).pack()])]}

    def status_values(self) -> dict[str, float]:
        v = {k: float(self.counts[k]) for k in ("rx_datagrams", "tx_datagrams", "rejected_malformed",
                                                "rejected_implausible")}
        v.update({k: float(n) for k, n in self.safety.counts.items()})
        v.update({k: float(n) for k, n in self.shell_counts.items()})
        v["damping"] = float(self.safety.mode == DAMPING)
        if self.state is not None:
            v["state_age_s"] = self.now - self.state_t
        return v
