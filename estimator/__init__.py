"""Frames -> feature points -> motion parameters. Pure numpy/OpenCV/numba; never imports rig."""
