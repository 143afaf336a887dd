"""One thin entry point per process: each wires a library node (or the sim plant, or the
recorder) to LCM and does nothing else."""
