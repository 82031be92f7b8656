"""The sensor rig configuration: a TOML file, one table per body site.

::

    # sensors.toml
    [rig]                       # optional
    timeout = 0.5               # s without samples before a sensor counts as dropped
    latency = 0.05              # s a frame waits for late samples (bounded latency)

    [sensor.lwrist]             # a canonical site: lwrist rwrist lankle rankle head chest pelvis
    driver = "witmotion"        # witmotion | xsens | bno08x | arduino | dualshock4
    port = "/dev/ttyUSB0"       # serial drivers: device path, COM port or pyserial URL
    baud = 115200               # optional, default 115200 (arduino, bno08x, xsens, witmotion)
    axis_map = "x,y,z"          # optional: site-frame axes as signed device axes ("-y,x,z")
    mount_euler_deg = [0, 0, 0] # optional: device -> site-frame rotation, Euler angles …
    mount_order = "XYZ"         # … in this scipy order (upper case intrinsic), default XYZ

    [sensor.rwrist]
    driver = "arduino"
    port = "/dev/ttyACM0"       # one receiver for several boards: the same port …
    device_id = "2"             # … and each board's id ($SMD.2 lines)

Per-driver keys: ``witmotion``: ``rate_hz`` (set the output rate at start);
``xsens``: ``configure`` (default true: GoToConfig, SetOutputConfiguration at
``rate_hz``, default 100, GoToMeasurement); ``arduino``: ``device_id``,
``accel_range_g``, ``gyro_range_dps`` (checked against the board's header);
``dualshock4``: none (the first controller found; no ``port``).

The axis map is applied first, then the mounting rotation:
``v_site = R_mount · A · v_device``; the orientation becomes
``q_site = q_device · (R_mount · A)⁻¹``.  Both must be proper rotations.
Errors name the file and the key (``sensors.toml: [sensor.lwrist] baud: …``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import SensorError

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - exercised on 3.9/3.10 only
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["DRIVERS", "SensorSpec", "RigConfig", "load_config", "parse_config", "parse_axis_map"]

#: Driver name -> (needs a port, keys it accepts beyond the common ones).
DRIVERS: dict[str, tuple[bool, frozenset[str]]] = {
    "witmotion": (True, frozenset({"rate_hz"})),
    "xsens": (True, frozenset({"configure", "rate_hz"})),
    "bno08x": (True, frozenset()),
    "arduino": (True, frozenset({"device_id", "accel_range_g", "gyro_range_dps"})),
    "dualshock4": (False, frozenset()),
}
_COMMON = frozenset({"driver", "port", "baud", "axis_map", "mount_euler_deg", "mount_order"})
_RIG_KEYS = frozenset({"timeout", "latency"})
_SITE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_AXIS = re.compile(r"^\s*([+-]?)([xyz])\s*$")


@dataclass(frozen=True)
class SensorSpec:
    """One ``[sensor.SITE]`` table.

    Attributes:
        site: the body site the device is worn at.
        driver: protocol name (a key of :data:`DRIVERS`).
        port: serial port, or ``""`` for USB devices.
        baud: serial baud rate.
        device_id: the device's id on a shared receiver, or None.
        transform: ``[3, 3]`` rotation ``R_mount · A`` from device to site axes.
        options: further driver keys (``rate_hz``, …).
    """

    site: str
    driver: str
    port: str = ""
    baud: int = 115200
    device_id: str | None = None
    transform: np.ndarray = field(default_factory=lambda: np.eye(3))
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def port_key(self) -> str:
        """Specs with the same key share one driver (one port, one reader)."""
        return self.port or f"usb:{self.driver}"


@dataclass(frozen=True)
class RigConfig:
    """The whole file: the sensors in file order and the rig settings."""

    sensors: tuple[SensorSpec, ...]
    timeout: float = 0.5
    latency: float = 0.05
    path: str = ""

    @property
    def sites(self) -> tuple[str, ...]:
        return tuple(s.site for s in self.sensors)


def parse_axis_map(text: str) -> np.ndarray:
    """``"-y,x,z"`` -> the ``[3, 3]`` matrix taking device axes to site axes.

    Each entry names the device axis (with sign) that becomes the site's x,
    y and z axis in turn.  Raises ValueError (the caller names the key).
    """
    parts = str(text).split(",")
    if len(parts) != 3:
        raise ValueError("must name three axes, e.g. 'x,y,z' or '-y,x,z'")
    m = np.zeros((3, 3))
    for row, part in enumerate(parts):
        match = _AXIS.match(part)
        if not match:
            raise ValueError(f"{part.strip()!r} is not an axis (x, y, z with an optional sign)")
        sign, axis = match.groups()
        m[row, "xyz".index(axis)] = -1.0 if sign == "-" else 1.0
    if not np.array_equal(np.abs(m).sum(axis=0), np.ones(3)):
        raise ValueError(f"{text!r} uses an axis twice")
    if np.linalg.det(m) < 0:
        raise ValueError(f"{text!r} is a mirror image (left-handed); flip the sign of one axis")
    return m


def _number(where: str, key: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (lo <= value <= hi):
        raise SensorError(f"{where} {key}: must be a number in [{lo:g}, {hi:g}], got {value!r}")
    return float(value)


def _spec(where: str, site: str, table: Any) -> SensorSpec:
    if not isinstance(table, dict):
        raise SensorError(f"{where}: must be a table of keys")
    if not _SITE.match(site):
        raise SensorError(f"{where}: {site!r} is not a site name (letters, digits, _)")
    driver = table.get("driver")
    if driver not in DRIVERS:
        raise SensorError(f"{where} driver: must be one of {', '.join(DRIVERS)}, got {driver!r}")
    needs_port, extra = DRIVERS[driver]
    unknown = sorted(set(table) - _COMMON - extra)
    if unknown:
        raise SensorError(
            f"{where}: unknown key {unknown[0]!r} for driver {driver!r} "
            f"(known: {', '.join(sorted(_COMMON | extra))})"
        )
    port = table.get("port", "")
    if needs_port and (not isinstance(port, str) or not port):
        raise SensorError(
            f'{where} port: the {driver} driver needs a serial port, e.g. port = "/dev/ttyUSB0"'
        )
    if not needs_port and port:
        raise SensorError(f"{where} port: the {driver} driver is a USB device and takes no port")
    baud = table.get("baud", 115200)
    if isinstance(baud, bool) or not isinstance(baud, int) or not (300 <= baud <= 12_000_000):
        raise SensorError(f"{where} baud: must be an integer baud rate, got {baud!r}")
    try:
        axes = parse_axis_map(table.get("axis_map", "x,y,z"))
    except ValueError as exc:
        raise SensorError(f"{where} axis_map: {exc}") from None
    euler = table.get("mount_euler_deg", [0, 0, 0])
    order = table.get("mount_order", "XYZ")
    if not isinstance(order, str) or not re.fullmatch(r"[XYZ]{3}|[xyz]{3}", order):
        raise SensorError(f"{where} mount_order: must be three of X Y Z (or x y z), got {order!r}")
    if (
        not isinstance(euler, list)
        or len(euler) != 3
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in euler)
    ):
        raise SensorError(f"{where} mount_euler_deg: must be three angles in degrees, got {euler!r}")
    try:
        mount = Rotation.from_euler(order, euler, degrees=True).as_matrix()
    except ValueError as exc:  # e.g. "XXY": consecutive axes must differ
        raise SensorError(f"{where} mount_order: {exc}") from None
    options: dict[str, Any] = {}
    device_id = None
    if "device_id" in table:
        device_id = table["device_id"]
        if isinstance(device_id, int) and not isinstance(device_id, bool):
            device_id = str(device_id)
        if not isinstance(device_id, str) or not re.fullmatch(r"[A-Za-z0-9_-]{1,16}", device_id):
            raise SensorError(f"{where} device_id: must be 1-16 letters, digits, _ or -, got {device_id!r}")
    for key in ("rate_hz", "accel_range_g", "gyro_range_dps"):
        if key in table:
            options[key] = _number(where, key, table[key], 0.1, 100_000)
    if "configure" in table:
        if not isinstance(table["configure"], bool):
            raise SensorError(f"{where} configure: must be true or false, got {table['configure']!r}")
        options["configure"] = table["configure"]
    return SensorSpec(site, driver, port, baud, device_id, mount @ axes, options)


def parse_config(data: dict[str, Any], path: str = "<config>") -> RigConfig:
    """Validate a parsed TOML document (see the module docstring)."""
    unknown = sorted(set(data) - {"sensor", "rig"})
    if unknown:
        raise SensorError(f"{path}: unknown table [{unknown[0]}] (expected [rig] and [sensor.SITE])")
    rig = data.get("rig", {})
    if not isinstance(rig, dict):
        raise SensorError(f"{path}: [rig] must be a table")
    bad = sorted(set(rig) - _RIG_KEYS)
    if bad:
        raise SensorError(f"{path}: [rig] unknown key {bad[0]!r} (known: {', '.join(sorted(_RIG_KEYS))})")
    timeout = _number(f"{path}: [rig]", "timeout", rig.get("timeout", 0.5), 0.01, 60)
    latency = _number(f"{path}: [rig]", "latency", rig.get("latency", 0.05), 0.0, 5)
    sensors = data.get("sensor")
    if not isinstance(sensors, dict) or not sensors:
        raise SensorError(f'{path}: no [sensor.SITE] tables (e.g. [sensor.lwrist] driver = "witmotion" …)')
    specs = tuple(_spec(f"{path}: [sensor.{site}]", site, table) for site, table in sensors.items())
    seen: dict[tuple[str, str | None], str] = {}
    for s in specs:
        key = (s.port_key, s.device_id)
        if key in seen:
            raise SensorError(
                f"{path}: [sensor.{s.site}] uses the same device as [sensor.{seen[key]}] "
                f"({s.port_key}{'' if s.device_id is None else ' id ' + s.device_id}); give each a device_id"
            )
        seen[key] = s.site
    by_port: dict[str, set[str]] = {}
    for s in specs:
        by_port.setdefault(s.port_key, set()).add(s.driver)
    for port, drivers in by_port.items():
        if len(drivers) > 1:
            raise SensorError(
                f"{path}: port {port} is given to several drivers ({', '.join(sorted(drivers))})"
            )
    shared = {s.port_key for s in specs if s.device_id is not None}
    for s in specs:
        if s.port_key in shared and s.device_id is None:
            raise SensorError(f"{path}: [sensor.{s.site}] device_id: needed, port {s.port_key} is shared")
    return RigConfig(specs, timeout, latency, path)


def load_config(path: str | PathLike[str]) -> RigConfig:
    """Read and validate a rig TOML file.

    Raises:
        SensorError: unreadable file, TOML syntax error, or a bad key (named).
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise SensorError(f"{path}: cannot read sensor config: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise SensorError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SensorError(f"{path}: TOML syntax error: {exc}") from None
    return parse_config(data, str(path))
