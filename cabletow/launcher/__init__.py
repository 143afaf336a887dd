"""``cabletow sim``: the launcher of a simulated run.

One concern per module: :mod:`~cabletow.launcher.settings` (the run's validated
configuration and the routing of ``--set``), :mod:`~cabletow.launcher.stack` (command lines and
environment of every process), :mod:`~cabletow.launcher.supervisor` (spawn, watch, restart,
stop), :mod:`~cabletow.launcher.fault_schedule` (kill/stop at sim times, FAULT_EVENT),
:mod:`~cabletow.launcher.split` and :mod:`~cabletow.launcher.relay` (``--split``'s namespaces
and Wi-Fi link), :mod:`~cabletow.launcher.record` (log metadata, summary),
:mod:`~cabletow.launcher.run` (the whole run), :mod:`~cabletow.launcher.bench_stack`
(``stack.realtime_factor``).
"""

from cabletow.launcher.bench_stack import bench_stack

__all__ = ["bench_stack"]
