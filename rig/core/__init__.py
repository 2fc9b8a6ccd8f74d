"""Domain pieces both pipelines share: calibration, expected parameters, metrics, estimator
settings, assignments, strict JSON, units."""
