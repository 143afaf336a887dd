"""Which processes a run starts, with which command lines and environment.

One :class:`ProcessSpec` per OS process: the recorder, the control processes (the seven of
:data:`cabletow.nodes.CONTROL_PROCESSES` by default, or the ``--processes`` list), the sim
plant and, for ``--split`` with the user-space link, the link relay. Pure: builds argv/env
from a :class:`~cabletow.launcher.settings.RunConfig`, starts nothing.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import shutil
import sys
from dataclasses import dataclass, field

from cabletow import nodes
from cabletow.launcher.settings import RunConfig
from cabletow.mcaplog.recorder import READY_LINE as RECORDER_READY
from cabletow.runtime import faults as F
from cabletow.runtime.runner import REMOTE_CHANNELS_ENV
from cabletow.unitree.protocol import LOCAL_PORT, ROBOT_PORT

CONTROL, PLANT, RECORDER, LINK = "control", "plant", "recorder", "link"

PROCESS_OUTPUTS: dict[str, tuple[str, ...]] = {
    "quadruped_estimator": ("BASE_STATE", "OBSTACLES"),
    "quadruped_observer": ("QUADRUPED_OBSERVER",),
    "quadruped_mpc": ("QUADRUPED_PLAN", "QUADRUPED_TRAJECTORY"),
    "quadruped_wbc": ("LOW_CMD", "QUADRUPED_GRF"),
    "quadrotor_observer": ("QUADROTOR_OBSERVER",),
    "quadrotor_mpc": ("QUADROTOR_COMMAND", "QUADROTOR_TRAJECTORY"),
    "px4_link": ("QUADROTOR_STATE",),
}
"""Channels each control process publishes (DESIGN.md table), joined with the node class's
``outputs`` when it declares them at class level."""


@dataclass
class ProcessSpec:
    name: str
    argv: list[str]
    role: str
    """control | plant | recorder | link."""
    env: dict[str, str] = field(default_factory=dict)
    """Variables set (value) or removed (None) on top of the launcher's environment."""
    restart: bool = False
    """Restart=on-failure (control processes only: the plant is the time master, the recorder
    owns the log file; their failure ends the run)."""
    ready_line: str | None = None
    """A stdout line that means "ready" (the recorder's); None: readiness is seen elsewhere."""
    netns: str | None = None
    """Named network namespace to run in (``ip netns exec``), None = the launcher's."""
    side: str = ""


def python() -> str:
    return sys.executable


def _pdeathsig() -> list[str]:
    """Children die with the launcher even if it is SIGKILLed (setpriv --pdeathsig)."""
    return ["setpriv", "--pdeathsig", "KILL", "--"] if shutil.which("setpriv") else []


def wrap(argv: list[str], netns: str | None) -> list[str]:
    prefix = ["ip", "netns", "exec", netns] if netns else []
    return prefix + _pdeathsig() + argv


def base_env(cfg: RunConfig) -> dict[str, str | None]:
    return {"PYTHONUNBUFFERED": "1", "LCM_DEFAULT_URL": cfg.lcm_url, "CABLETOW_CLOCK": "sim",
            F.ENV: None, REMOTE_CHANNELS_ENV: None}


def node_outputs(name: str) -> set[str]:
    out = set(PROCESS_OUTPUTS.get(name, ()))
    entry = nodes.REGISTRY.get(name)
    if entry is not None:
        try:
            cls = getattr(importlib.import_module(entry.module), entry.node_class)
            out |= set(getattr(cls, "outputs", ()) or ())
        except (ImportError, AttributeError):
            pass
    return out


def remote_channels(cfg: RunConfig, name: str) -> list[str]:
    """Channels published by the other robot's launched processes (never waited for)."""
    side = cfg.sides.get(name, "")
    out: set[str] = set()
    for other in cfg.processes:
        if cfg.sides.get(other, "") not in ("", side):
            out |= node_outputs(other)
    return sorted(out)


def control_argv(cfg: RunConfig, name: str, extra: list[str] | None = None) -> list[str]:
    if importlib.util.find_spec(f"processes.{name}") is not None:
        argv = [python(), "-m", f"processes.{name}"]
    else:
        argv = [python(), "-m", "cabletow.nodes", name]
    argv += ["--lcm-url", cfg.lcm_url, "--clock", "sim"]
    if not cfg.lockstep:
        argv.append("--no-lockstep")
    if name in cfg.node_params:  # checked and complete: the parameters the log records
        argv += ["--params-json", cfg.node_params[name]]
    return argv + list(extra or ())


def control_spec(cfg: RunConfig, name: str, netns: str | None = None,
                 extra: list[str] | None = None) -> ProcessSpec:
    """extra: more arguments (px4_link's ``--autopilot``/``--bind`` across ``--split``)."""
    env = base_env(cfg)
    message_faults = [f for f in cfg.parsed_faults() if f.kind in F.MESSAGE_KINDS]
    if message_faults:
        env[F.ENV] = F.to_env(message_faults, cfg.seed)
    if cfg.split:
        env[REMOTE_CHANNELS_ENV] = ",".join(remote_channels(cfg, name))
    return ProcessSpec(name, wrap(control_argv(cfg, name, extra), netns), CONTROL, env, restart=True,
                       netns=netns, side=cfg.sides.get(name, ""))


UNITREE_LINK_LOCAL_ARGS = ["--robot", f"127.0.0.1:{ROBOT_PORT}", "--bind", f"127.0.0.1:{LOCAL_PORT}"]
"""unitree_link's endpoints in a one-namespace run: the sim plant's A1 emulator on loopback."""


def low_cmd_source(cfg: RunConfig) -> str:
    """The process whose commands reach the plant's A1: the WBC, or the one between them."""
    interface = cfg.scenario_sets.get("quadruped.interface", "lcm")
    return nodes.INTERFACE_PROCESSES.get(interface, "quadruped_wbc")


def plant_spec(cfg: RunConfig, netns: str | None = None, px4_bind: str | None = None,
               px4_remote: str | None = None, a1: tuple[str, str] | None = None) -> ProcessSpec:
    """a1: (--a1-bind, --a1-remote) of the A1 emulator across ``--split``."""
    argv = [python(), "-m", "processes.sim_plant", cfg.scenario, "--lcm-url", cfg.lcm_url,
            "--duration", repr(cfg.duration_s)]
    if cfg.lockstep:
        argv.append("--lockstep")
        if low_cmd_source(cfg) not in cfg.processes:
            argv.append("--no-wait-low-cmd")
        if "px4_link" not in cfg.processes:
            argv.append("--no-wait-mavlink")
    for key, value in cfg.scenario_sets.items():
        argv += ["--set", f"{key}={value}"]
    for f in cfg.parsed_faults():
        if f.kind in ("mavlink-loss", "push"):
            argv += ["--fault", f.spec]
    if px4_bind:
        argv += ["--px4-bind", px4_bind]
    if px4_remote:
        argv += ["--px4-remote", px4_remote]
    if a1:
        argv += ["--a1-bind", a1[0], "--a1-remote", a1[1]]
    if cfg.viewer:
        argv.append("--viewer")
    return ProcessSpec("sim_plant", wrap(argv, netns), PLANT, base_env(cfg), netns=netns)


def recorder_spec(cfg: RunConfig, meta_json: str, final_meta_json: str,
                  netns: str | None = None) -> ProcessSpec:
    argv = [python(), "-m", "processes.recorder", "--out", cfg.log_path, "--lcm-url", cfg.lcm_url,
            "--meta-json", meta_json, "--final-meta-json", final_meta_json, "--log-time", "sim"]
    return ProcessSpec("recorder", wrap(argv, netns), RECORDER, base_env(cfg),
                       ready_line=RECORDER_READY, netns=netns)


def environ(spec: ProcessSpec) -> dict[str, str]:
    env = dict(os.environ)
    for key, value in spec.env.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return env
