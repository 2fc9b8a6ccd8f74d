"""The command line: the only package that knows argparse, stdout and exit codes. One module per
command group (run, analyze, info, report) over the library packages below it."""
