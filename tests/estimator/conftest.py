import sys
from pathlib import Path

# The repository root (for `import estimator`) and this folder (for `import est_synth`).
for path in (Path(__file__).resolve().parents[2], Path(__file__).resolve().parent):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
