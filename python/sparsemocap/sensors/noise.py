"""A seeded error model for accelerometers, with datasheet presets.

For each site the model draws, once, a constant zero-g offset, scale-factor
and cross-axis errors and a mounting misalignment; per sample it adds white
noise and a bias random walk; finally it clips to the full-scale range and
quantises to the ADC step.  With the true reading ``a`` (sensor frame)::

    a_mis = R_misᵀ a                       (sensor axes tilted by the strap)
    y     = (I + S + C) a_mis + b0 + b_rw(t) + n(t)
    y     = quantise(clip(y, ±range))

* ``S = diag(s)``, ``s_i ~ U(±scale_error)``; ``C`` off-diagonal,
  ``C_ij ~ U(±cross_axis)``; ``b0_i ~ U(±bias_mg[i])``.
* ``R_mis``: a rotation by exactly ``misalignment_deg`` about a uniformly
  random axis (a strap that is off by that angle in an unknown direction).
* White noise: ``n ~ N(0, σ²)`` per axis and sample, with
  ``σ = ND · √B`` where ``ND`` is the noise density (µg/√Hz, converted with
  1 g = 9.80665 m/s²) and ``B`` the noise bandwidth in Hz, by default the
  Nyquist band ``fs/2`` (an ideal anti-alias filter).  For a first-order
  low-pass of cut-off ``f_c`` set ``bandwidth_hz = 1.57·f_c`` (its
  noise-equivalent bandwidth).
* Bias random walk: ``b_rw[k] = b_rw[k−1] + N(0, K²·dt)`` with ``K`` in
  µg/√s and ``dt = 1/fs``, starting at 0.
* Quantisation: ``LSB = 2·range / 2^bits`` (two's complement codes
  ``−2^(bits−1) … 2^(bits−1)−1``, so the top code is one LSB below +range).

NaN samples (missing data) stay NaN; since the gain matrix mixes axes, a
sample with any NaN axis comes out NaN on all three.  The same seed gives bit-identical
output; the ``ideal`` preset returns the input unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import SensorError
from ..virtual_sensors import SensorSignals

__all__ = ["G_UNIT", "SensorErrorModel", "PRESETS", "get_preset", "apply", "white_noise_sigma"]

#: The "g" of datasheets (standard gravity), m/s², used to convert mg and µg.
#: The simulation's gravity (9.81) is a separate, rounded constant.
G_UNIT = 9.80665


@dataclass(frozen=True)
class SensorErrorModel:
    """Error parameters of one accelerometer type (see the module docstring).

    Attributes:
        name: label written to recordings.
        bias_mg: per sensor axis (x, y, z), half-width of the uniform range
            the constant zero-g offset is drawn from, mg.
        noise_density_ug: white noise density, µg/√Hz.
        bandwidth_hz: noise bandwidth ``B``; ``None`` = half the sample rate.
        bias_random_walk_ug: bias random walk ``K``, µg/√s.
        scale_error: scale-factor error range, fraction (0.03 = ±3 %).
        cross_axis: cross-axis sensitivity range, fraction.
        misalignment_deg: mounting misalignment angle, degrees.
        range_g: full-scale range ±g; ``None`` = no clipping.
        bits: ADC word length; ``None`` = no quantisation (needs ``range_g``).
    """

    name: str = "custom"
    bias_mg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise_density_ug: float = 0.0
    bandwidth_hz: float | None = None
    bias_random_walk_ug: float = 0.0
    scale_error: float = 0.0
    cross_axis: float = 0.0
    misalignment_deg: float = 0.0
    range_g: float | None = None
    bits: int | None = None

    def __post_init__(self) -> None:
        bias = tuple(float(b) for b in self.bias_mg)
        if len(bias) != 3 or any(not np.isfinite(b) or b < 0 for b in bias):
            raise SensorError(f"error model {self.name!r}: bias_mg must be 3 non-negative numbers")
        object.__setattr__(self, "bias_mg", bias)
        for attr in (
            "noise_density_ug",
            "bias_random_walk_ug",
            "scale_error",
            "cross_axis",
            "misalignment_deg",
        ):
            value = getattr(self, attr)
            if not (np.isfinite(value) and value >= 0):
                raise SensorError(f"error model {self.name!r}: {attr} must be ≥ 0, got {value}")
        for attr in ("bandwidth_hz", "range_g"):
            value = getattr(self, attr)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise SensorError(f"error model {self.name!r}: {attr} must be positive, got {value}")
        if self.bits is not None:
            if self.range_g is None:
                raise SensorError(f"error model {self.name!r}: quantisation (bits) needs range_g")
            if not (isinstance(self.bits, int) and 2 <= self.bits <= 32):
                raise SensorError(f"error model {self.name!r}: bits must be an integer in 2…32")

    @property
    def lsb(self) -> float | None:
        """Quantisation step, m/s² (``None`` without quantisation)."""
        if self.bits is None or self.range_g is None:
            return None
        return 2.0 * self.range_g * G_UNIT / 2**self.bits

    def is_ideal(self) -> bool:
        """True when the model changes nothing."""
        return self == replace(SensorErrorModel(), name=self.name)


PRESETS: Mapping[str, SensorErrorModel] = {
    "ideal": SensorErrorModel(name="ideal"),
    # InvenSense "MPU-6000 and MPU-6050 Product Specification", PS-MPU-6000A-00
    # rev. 3.4 (2013-08-19), section 6.2 Accelerometer Specifications.  Every
    # figure used there is in the TYPICAL column (no min/max is guaranteed):
    #   zero-g initial calibration tolerance ±50 mg X/Y, ±80 mg Z (typ., after
    #   MSL3 preconditioning); noise power spectral density 400 µg/√Hz (typ., at
    #   10 Hz, AFS_SEL=0, ODR 1 kHz; assumed the same on the other ranges);
    #   sensitivity initial calibration tolerance ±3 %; cross-axis sensitivity
    #   ±2 %; 16-bit ADC; full scale ±2/4/8/16 g.
    # We pick ±8 g (AFS_SEL=2, 4096 LSB/g): the ±2 g power-on default clips
    # arm swings.  The datasheet gives no bias random walk (only zero-g change
    # with temperature, ±35/±60 mg over 0–70 °C, not modelled): 0 here.
    "mpu6050": SensorErrorModel(
        name="mpu6050",
        bias_mg=(50.0, 50.0, 80.0),
        noise_density_ug=400.0,
        scale_error=0.03,
        cross_axis=0.02,
        range_g=8.0,
        bits=16,
    ),
    # Xsens "MTi 1-series Datasheet", document MT0512P (rev. 2019.A),
    # accelerometer specifications (typical values): standard full range
    # ±16 g, noise density 120 µg/√Hz, in-run bias stability 0.03 mg, -3 dB
    # bandwidth 324 Hz (Z 262 Hz), non-linearity 0.5 % FS.  The module is
    # factory calibrated and outputs floating-point SI values, so no
    # quantisation; the datasheet states no residual zero-g offset,
    # scale-factor or cross-axis tolerance, so those are 0 here, and the
    # in-run bias stability (a flicker floor of 30 µg) is negligible next to
    # the white noise and not modelled.  The MTi-600 series has a lower
    # density; the 1-series figure is the conservative choice for "MTi-class".
    "xsens-mti": SensorErrorModel(name="xsens-mti", noise_density_ug=120.0, range_g=16.0),
}


def get_preset(name: str) -> SensorErrorModel:
    """The preset called ``name``; :class:`SensorError` listing the known ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise SensorError(f"unknown sensor noise preset {name!r}; known: {', '.join(PRESETS)}") from None


def white_noise_sigma(model: SensorErrorModel, fs: float) -> float:
    """Per-axis white-noise standard deviation, m/s²: ``ND · √B``."""
    bandwidth = fs / 2.0 if model.bandwidth_hz is None else model.bandwidth_hz
    return model.noise_density_ug * 1e-6 * G_UNIT * float(np.sqrt(bandwidth))


def _random_rotation(rng: np.random.Generator, angle_deg: float) -> Rotation:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return Rotation.from_rotvec(np.deg2rad(angle_deg) * axis)


def _one_site(
    values: np.ndarray, model: SensorErrorModel, fs: float, rng: np.random.Generator
) -> tuple[np.ndarray, Rotation]:
    """Apply the model to the ``[T, 3]`` readings of one sensor; also returns its misalignment."""
    t = values.shape[0]
    # Draw order is fixed (per-site constants, then per-sample series) so a
    # seed always maps to the same errors.
    misalign = _random_rotation(rng, model.misalignment_deg)
    bias = rng.uniform(-1.0, 1.0, size=3) * np.asarray(model.bias_mg) * 1e-3 * G_UNIT
    gain = np.eye(3) + np.diag(rng.uniform(-model.scale_error, model.scale_error, size=3))
    cross = rng.uniform(-model.cross_axis, model.cross_axis, size=(3, 3))
    gain += cross * (1.0 - np.eye(3))
    noise = rng.normal(size=(t, 3)) * white_noise_sigma(model, fs)
    walk_sigma = model.bias_random_walk_ug * 1e-6 * G_UNIT * np.sqrt(1.0 / fs)
    walk = np.cumsum(rng.normal(size=(t, 3)) * walk_sigma, axis=0)

    y = misalign.inv().apply(values) if model.misalignment_deg else values.copy()
    y = y @ gain.T + bias + walk + noise
    if model.range_g is not None:
        full = model.range_g * G_UNIT
        lsb = model.lsb
        if lsb is None:
            y = np.clip(y, -full, full)
        else:
            half = 2 ** (model.bits - 1)  # type: ignore[operator]
            y = np.clip(np.round(y / lsb), -half, half - 1) * lsb
    return y, misalign


def apply(signals: SensorSignals, model: SensorErrorModel | str, seed: int | None = 0) -> SensorSignals:
    """Corrupt ``signals`` with ``model`` (a :class:`SensorErrorModel` or a
    preset name), reproducibly: ``numpy.random.default_rng(seed)``.

    Each site gets its own constant errors, drawn in site order.  Missing
    (NaN) samples stay missing.  Returns new signals; the input is not modified.  The model is
    meant for ``specific_force`` signals (what the chip measures); on
    ``free`` signals clipping and quantisation act on the free acceleration.
    """
    model = get_preset(model) if isinstance(model, str) else model
    meta = dict(signals.metadata)
    meta["noise"] = model.name
    if model.is_ideal():
        quats = None if signals.orientations is None else signals.orientations.copy()
        return replace(signals, values=signals.values.copy(), metadata=meta, orientations=quats)
    meta["seed"] = str(seed)
    rng = np.random.default_rng(seed)
    values = np.asarray(signals.values, dtype=np.float64)
    out = np.empty_like(values)
    missing = np.isnan(values)
    # NaNs would spread through the gain matrix; zero them, restore afterwards.
    clean = np.where(missing, 0.0, values)
    quats = None if signals.orientations is None else signals.orientations.copy()
    for s in range(values.shape[1]):
        out[:, s], misalign = _one_site(clean[:, s], model, signals.fps, rng)
        if quats is not None and model.misalignment_deg:
            # the tilted sensor's frame is the site's rotated by R_mis: q = q_site · R_mis
            good = np.isfinite(quats[:, s]).all(axis=1)
            if good.any():
                quats[good, s] = (Rotation.from_quat(quats[good, s]) * misalign).as_quat()
    out[missing.any(axis=2)] = np.nan
    return replace(signals, values=out, metadata=meta, orientations=quats)
