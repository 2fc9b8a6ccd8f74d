"""Hardware drivers behind small Protocols (drivers.interfaces); never imports rig or estimator."""
