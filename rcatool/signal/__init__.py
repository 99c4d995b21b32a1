"""Signal processing of the logged temperatures: Kalman derivative estimator, drift trackers, noise models.

Knows nothing of valves or faults: arrays in, arrays out.
"""
