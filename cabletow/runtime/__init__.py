"""Node runtime: message registry and strict decoding, the node contract, the LCM runner,
clocks, private network namespaces and systemd notification."""
