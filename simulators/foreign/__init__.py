"""A corpus of foreign test logs: scenes and conditions none of rig's renderers or tests contain,
each with its exact truth motion, written by third-party MCAP writers (see cases.py)."""
