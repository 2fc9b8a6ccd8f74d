# %% [markdown]
# # Error over time of one run, from Python
# Run the speed protocol on the simulated rig, open its log, and plot estimate minus expected.
# The tests execute this file (tests/api/test_api_example.py); LOG_DIR may point elsewhere.

# %%
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless here; drop this line in a notebook
import matplotlib.pyplot as plt

import rig

out = Path(os.environ.get("LOG_DIR", "logs"))
protocol = Path(__file__).resolve().parents[2] / "protocols" / "nanocube_translation_speed.py"

# %% one run at 4 um/s, with who and what in the log's metadata
outcome = rig.run_protocol(protocol, out=out / "example.mcap", params={"speed_um_s": 4.0},
                           metadata={"sample": "tip-3", "operator": "me"})
run = rig.open(outcome.log)
print(run, run.params, run.user, run.wall_start)

# %% error over time, seconds from the profile start
df = run.to_pandas()
errors = df[["t_s", "b1_error_px_s", "b2_error_px_s"]]
print(errors.describe())

# %% a plot
ax = errors.plot(x="t_s", xlabel="t from profile start (s)", ylabel="estimate - expected (px/s)")
ax.figure.savefig(out / "example_error.png", dpi=100)

# %% the same log re-analysed with a slower filter, scored
smooth = rig.analyze(run, tau_p=0.3)
print(smooth.metrics_frame())
