"""Fuzzing of the wire decoders, the NodeDriver input path and the LcmRunner (issue 8)."""
