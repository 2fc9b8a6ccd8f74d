"""rig: run motion-estimation experiments on a stage and a camera, log them to MCAP, compare."""

__version__ = "0.1.0"
