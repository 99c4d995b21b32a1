"""The diagnosis stages: front end, observers, detectors, fits, and the decision rule.

Everything here works on arrays of one record (or one chunk with carried
state); :mod:`rcatool.engine` drives it over a record.
"""
