"""`python -m simulators.ur_sim [--host H]`."""
from simulators.ur_sim import main

raise SystemExit(main())
