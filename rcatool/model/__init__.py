"""The plant model: parameters, fault catalog, valve and process physics, replay, simulator, plant check.

Lowest pipeline stage above :mod:`rcatool.io`: every other stage reads the
model, the model reads nothing of them.
"""
