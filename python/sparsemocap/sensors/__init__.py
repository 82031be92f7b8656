"""Sensors: real devices and error models of real accelerometers.

* :mod:`~sparsemocap.sensors.base` -- the driver contract (:class:`Sample`,
  ``read(timeout)``, stats) and the serial/USB transports.
* Drivers, one module per protocol: :mod:`~sparsemocap.sensors.witmotion`
  (WT901/JY901), :mod:`~sparsemocap.sensors.xsens` (MTi, Xbus),
  :mod:`~sparsemocap.sensors.bno08x` (UART-RVC),
  :mod:`~sparsemocap.sensors.arduino` (the project's line protocol for
  MPU-6050 / ICM-20948 boards), :mod:`~sparsemocap.sensors.dualshock4` (USB).
* :mod:`~sparsemocap.sensors.config` and :mod:`~sparsemocap.sensors.rig` --
  several devices at once, from a TOML file, on the database frame clock.
* :mod:`sparsemocap.sensors.noise` turns ideal virtual-sensor signals into what
  a given accelerometer would report (bias, noise, scale and cross-axis error,
  misalignment, clipping, quantisation), seeded and reproducible.
"""

from __future__ import annotations

from .noise import PRESETS, SensorErrorModel, apply, get_preset

__all__ = ["PRESETS", "SensorErrorModel", "apply", "get_preset"]
