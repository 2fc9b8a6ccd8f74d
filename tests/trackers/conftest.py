import sys
from pathlib import Path

# The repository root (for `import estimator`, `import drivers`) and this folder (for the helpers).
for path in (Path(__file__).resolve().parents[2], Path(__file__).resolve().parent):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
