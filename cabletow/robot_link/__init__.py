"""The robot-to-robot link: the exchange table, the signed datagram, the UDP shell (the node is
:mod:`cabletow.nodes.robot_link`; the emulated Wi-Fi of ``sim --split`` is
:mod:`cabletow.launcher.wifi`)."""
