"""Process shells: the sockets around a node that talks to something other than LCM (the A1's
legged SDK datagrams, PX4's MAVLink, the other robot's signed datagrams). Each hands the node
what it read as an ordinary inbox input and sends what it produced; ``processes/`` calls their
``main``. They sit above :mod:`cabletow.nodes` and below ``processes/``."""
