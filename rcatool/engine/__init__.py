"""Running diagnoses: the one chunked engine, calibration, batches and their executors."""
