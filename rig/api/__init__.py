"""rig from Python: open a log as a Run, re-analyse and compare, export, list a folder of runs.

The names users call are re-exported lazily by the `rig` package itself (`rig.open`,
`rig.analyze`, ...), so `import rig` stays as light as a protocol script needs. docs/python.md
is the guide.
"""
