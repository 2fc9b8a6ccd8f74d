"""Re-analysis of logs: prepare a log once, estimate many times (analysis), batches over
executors (inline, process pool, Dask), and the HTML page of one analysed log."""
