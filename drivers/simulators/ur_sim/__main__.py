"""`python -m drivers.simulators.ur_sim [--host H]`."""
from drivers.simulators.ur_sim import main

raise SystemExit(main())
