"""Sensors: error models of real accelerometers (and, later, device I/O).

:mod:`sparsemocap.sensors.noise` turns ideal virtual-sensor signals into what
a given accelerometer would report (bias, noise, scale and cross-axis error,
misalignment, clipping, quantisation), seeded and reproducible.
"""

from __future__ import annotations

from .noise import PRESETS, SensorErrorModel, apply, get_preset

__all__ = ["PRESETS", "SensorErrorModel", "apply", "get_preset"]
