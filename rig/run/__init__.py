"""One experiment: profiles, the protocol loader, the limit check, the runner and the
calibration measurement; run_protocol() (experiment) ties them together."""
