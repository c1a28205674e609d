"""Depth-sensor models' parameters and the preset table (the kernels that apply them: :mod:`.sensor`).

The frozen dataclasses a :class:`SensorModel` is made of (:class:`AxialNoise`, :class:`LateralNoise`,
:class:`DisparityQuantisation`, :class:`ProjectorShadow`, :class:`EdgeEffects`, :class:`Dropout`), each
checking its numbers, the published axial-noise constants, and the five presets with :data:`SENSOR_PRESETS`
holding them by name, as scenario files name them. Sources of the constants and the choices made are in the
module docstring of :mod:`.sensor`; the presets' numbers and sources are tabled in ``docs/sensors.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..camera import Intrinsics

__all__ = ["AxialNoise", "LateralNoise", "DisparityQuantisation", "ProjectorShadow", "EdgeEffects",
           "Dropout", "SensorModel", "NGUYEN_2012_AXIAL", "FANKHAUSER_2015_AXIAL", "KINECT_V1",
           "KINECT_V2", "AZURE_KINECT_NFOV_UNBINNED", "AZURE_KINECT_WFOV_BINNED", "REALSENSE_D435", "SENSOR_PRESETS"]

_HALF_PI = math.pi / 2.0


def _check_number(owner: str, name: str, value, low=-math.inf, high=math.inf, low_open=False) -> None:
    ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool) and math.isfinite(value)
    if ok:
        ok = (value > low if low_open else value >= low) and value <= high
    if not ok:
        bounds = f"{'>' if low_open else '>='} {low} and <= {high}"
        raise ValueError(f"Expected {owner}.{name} a finite number {bounds}, got {value!r}")


@dataclass(frozen=True)
class AxialNoise:
    """``sigma_z(z, theta) [m] = c0 + c1 (z - z0) + c2 (z - z0)^2 + k z^p (theta / (pi/2 - theta))^2``.

    z in metres. :data:`NGUYEN_2012_AXIAL` and :data:`FANKHAUSER_2015_AXIAL` hold the published
    constants. Defaults are Nguyen et al. (2012), Kinect v1.
    """

    c0_m: float = 0.0012
    c1: float = 0.0
    c2_per_m: float = 0.0019
    z0_m: float = 0.4
    angle_gain: float = 0.0001
    angle_power: float = -0.5

    def __post_init__(self):
        for name in ("c0_m", "c1", "c2_per_m", "z0_m", "angle_gain", "angle_power"):
            _check_number("AxialNoise", name, getattr(self, name))

    def sigma_m(self, z_m, theta_rad) -> np.ndarray:
        """The formula, vectorised; ``z_m > 0``, ``0 <= theta_rad < pi/2``."""
        z, theta = np.asarray(z_m, dtype=np.float64), np.asarray(theta_rad, dtype=np.float64)
        dz = z - self.z0_m
        ratio = theta / (_HALF_PI - theta)
        return self.c0_m + self.c1 * dz + self.c2_per_m * dz * dz + self.angle_gain * z**self.angle_power * ratio**2


#: Nguyen, Izadi & Lovell (3DIMPVT 2012): ``0.0012 + 0.0019 (z - 0.4)^2 + 0.0001/sqrt(z) * ratio^2``.
NGUYEN_2012_AXIAL = AxialNoise()
#: Fankhauser et al. (ICAR 2015), Kinect v2: ``[mm] 1.5 - 0.5 z + 0.3 z^2 + 0.1 z^1.5 * ratio^2``.
FANKHAUSER_2015_AXIAL = AxialNoise(0.0015, -0.0005, 0.0003, 0.0, 0.0001, 1.5)


@dataclass(frozen=True)
class LateralNoise:
    """``sigma_L(theta) [px] = sigma0_px + angle_gain_px * theta / (pi/2 - theta)`` (Nguyen et al. 2012)."""

    sigma0_px: float = 0.8
    angle_gain_px: float = 0.035

    def __post_init__(self):
        _check_number("LateralNoise", "sigma0_px", self.sigma0_px, 0.0, 100.0)
        _check_number("LateralNoise", "angle_gain_px", self.angle_gain_px, 0.0, 100.0)


@dataclass(frozen=True)
class DisparityQuantisation:
    """Kinect v1 11-bit disparity: ``d = round(offset - scale_m / Z + N(0, sigma_d))``, ``Z' = scale_m / (offset - d)``.

    Constants of the NYU Depth v2 toolbox (checked on NYU_depth.pgm); one step is ``Z^2 / scale_m``.
    """

    scale_m: float = 351.3
    offset: float = 1092.5
    sigma_d: float = 0.0

    def __post_init__(self):
        _check_number("DisparityQuantisation", "scale_m", self.scale_m, 0.0, low_open=True)
        _check_number("DisparityQuantisation", "offset", self.offset)
        _check_number("DisparityQuantisation", "sigma_d", self.sigma_d, 0.0, 100.0)

    def step_m(self, z_m) -> np.ndarray:
        """Depth step of one disparity unit at ``z_m`` (metres)."""
        return np.asarray(z_m, dtype=np.float64) ** 2 / self.scale_m


@dataclass(frozen=True)
class ProjectorShadow:
    """The IR projector, ``baseline_m`` along camera +x (Kinect v1: 7.5 cm), and its row z-buffer."""

    baseline_m: float = 0.075
    tolerance_m: float = 0.01
    supersample: int = 4

    def __post_init__(self):
        _check_number("ProjectorShadow", "baseline_m", self.baseline_m, -10.0, 10.0)
        _check_number("ProjectorShadow", "tolerance_m", self.tolerance_m, 0.0)
        if isinstance(self.supersample, bool) or not isinstance(self.supersample, int) or not 2 <= self.supersample <= 16:
            raise ValueError(f"Expected ProjectorShadow.supersample an integer in 2..16, got {self.supersample!r}")


@dataclass(frozen=True)
class EdgeEffects:
    """Missing readings and flying pixels within ``radius_px`` of a depth discontinuity."""

    radius_px: int = 1
    jump_fraction: float = 0.05
    dropout_prob: float = 0.5
    flying_prob: float = 0.0

    def __post_init__(self):
        if isinstance(self.radius_px, bool) or not isinstance(self.radius_px, int) or not 0 <= self.radius_px <= 8:
            raise ValueError(f"Expected EdgeEffects.radius_px an integer in 0..8, got {self.radius_px!r}")
        _check_number("EdgeEffects", "jump_fraction", self.jump_fraction, 0.0, low_open=True)
        _check_number("EdgeEffects", "dropout_prob", self.dropout_prob, 0.0, 1.0)
        _check_number("EdgeEffects", "flying_prob", self.flying_prob, 0.0, 1.0)
        if self.dropout_prob + self.flying_prob > 1.0:
            raise ValueError(f"Expected EdgeEffects.dropout_prob + flying_prob <= 1, got {self.dropout_prob} + {self.flying_prob}")


@dataclass(frozen=True)
class Dropout:
    """Random missing readings: ``prob`` per pixel, rising linearly to 1 from ``grazing_start_rad`` to 90 deg."""

    prob: float = 0.005
    grazing_start_rad: float = math.radians(70.0)

    def __post_init__(self):
        _check_number("Dropout", "prob", self.prob, 0.0, 1.0)
        _check_number("Dropout", "grazing_start_rad", self.grazing_start_rad, 0.0, _HALF_PI - 1e-3)

    def probability(self, theta_rad) -> np.ndarray:
        ramp = np.clip((np.asarray(theta_rad, dtype=np.float64) - self.grazing_start_rad) / (_HALF_PI - self.grazing_start_rad), 0.0, 1.0)
        return self.prob + (1.0 - self.prob) * ramp


@dataclass(frozen=True)
class SensorModel:
    """A depth sensor: geometry, noise, quantisation, missing data and range (metres, radians).

    Working range: a reading (after noise and quantisation) nearer than ``near_m`` or further than
    ``far_m`` is returned as 0, no reading, never clamped to the limit. Every preset in
    :data:`SENSOR_PRESETS` sets its device's working range (``docs/sensors.md`` gives each one's
    source, and where a real device may still report a value beyond it).
    """

    name: str
    intrinsics: Intrinsics
    axial: AxialNoise = NGUYEN_2012_AXIAL
    lateral: LateralNoise = LateralNoise()
    disparity: DisparityQuantisation | None = DisparityQuantisation()
    shadow: ProjectorShadow | None = ProjectorShadow()
    edges: EdgeEffects = EdgeEffects()
    dropout: Dropout = Dropout()
    near_m: float = 0.5
    far_m: float = 4.5
    storage_step_m: float = 0.001
    max_incidence_rad: float = math.radians(85.0)

    def __post_init__(self):
        if not isinstance(self.intrinsics, Intrinsics):
            raise ValueError(f"Expected SensorModel.intrinsics an Intrinsics, got {type(self.intrinsics).__name__}")
        if self.intrinsics.has_distortion:
            raise ValueError(f"Expected undistorted (pinhole) intrinsics, got distortion {self.intrinsics.distortion}")
        for name, kind in (("axial", AxialNoise), ("lateral", LateralNoise), ("edges", EdgeEffects), ("dropout", Dropout)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"Expected SensorModel.{name} a {kind.__name__}, got {type(getattr(self, name)).__name__}")
        for name, kind in (("disparity", DisparityQuantisation), ("shadow", ProjectorShadow)):
            if getattr(self, name) is not None and not isinstance(getattr(self, name), kind):
                raise ValueError(f"Expected SensorModel.{name} a {kind.__name__} or None, got {type(getattr(self, name)).__name__}")
        _check_number("SensorModel", "near_m", self.near_m, 0.0)
        _check_number("SensorModel", "far_m", self.far_m, self.near_m, low_open=True)
        _check_number("SensorModel", "storage_step_m", self.storage_step_m, 0.0, 1.0)
        _check_number("SensorModel", "max_incidence_rad", self.max_incidence_rad, 0.0, _HALF_PI - 1e-3)

    def axial_sigma_m(self, z_m, theta_rad) -> np.ndarray:
        """Axial noise as applied (``theta`` clipped at ``max_incidence_rad``)."""
        return self.axial.sigma_m(z_m, np.minimum(theta_rad, self.max_incidence_rad))

    def lateral_sigma_px(self, theta_rad) -> np.ndarray:
        theta = np.minimum(np.asarray(theta_rad, dtype=np.float64), self.max_incidence_rad)
        return self.lateral.sigma0_px + self.lateral.angle_gain_px * theta / (_HALF_PI - theta)


#: Kinect v1 (structured light), ROS default intrinsics (fx = fy = 525, cx = 319.5, cy = 239.5).
#: OpenNI-driven Kinects (as the paper's) report up to 8-10 m (the TUM frame here reaches 9.3 m), with
#: the noise growing as z^2; the SDK's "default range" of 4 m is a recommendation, not a cut. This pinhole
#: spans 62.7 x 49.1 deg, wider than the nominal 57 x 43 (which f of about 580 px, as NYU's calibration, gives).
KINECT_V1 = SensorModel("kinect_v1", Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480), far_m=8.0)
#: Kinect v2 (time of flight): Fankhauser noise, no quantisation or shadow, flying pixels at edges.
#: Typical libfreenect2 intrinsics (f = 365 px: 70.1 x 60.3 deg, the nominal 70.6 x 60). Range 0.5-4.5 m: the
#: SDK's DepthMinReliableDistance / DepthMaxReliableDistance, and libfreenect2's default MinDepth / MaxDepth clip.
KINECT_V2 = SensorModel(
    "kinect_v2", Intrinsics(365.0, 365.0, 256.0, 212.0, 512, 424), axial=FANKHAUSER_2015_AXIAL,
    lateral=LateralNoise(0.5, 0.0), disparity=None, shadow=None,
    edges=EdgeEffects(radius_px=1, jump_fraction=0.05, dropout_prob=0.3, flying_prob=0.4), dropout=Dropout(prob=0.002),
    near_m=0.5, far_m=4.5)

# Azure Kinect DK (AMCW time of flight). Microsoft's hardware specification gives per mode the resolution,
# the field of interest and the operating range, with "random error std. dev. <= 17 mm, typical systematic
# error < 11 mm + 0.1 % of distance" (and "depth may be provided outside of the operating range ... depending
# on an object's reflectivity": the presets cut at the range). Noise is ours: Fankhauser's Kinect v2 curve
# (1.3-3.4 mm at 1-3.5 m), inside the 17 mm bound; Sensors 22(7):2469 (2022) measured the Azure Kinect's random
# error comparable to the Kinect v2's below 2.5 m and lower beyond. Systematic error is not modelled. So both
# modes are the Kinect v2 model (ToF: flying pixels at edges, no disparity, no projector shadow) with their own
# geometry and range.
#: NFOV unbinned, 640x576, 0.5-3.86 m. Intrinsics are a real device's factory calibration (the pyk4a test
#: recording's calibration.json, converted to this mode as the Sensor SDK does: normalised values times 1024,
#: minus the crop (192, 180) and half a pixel), without its lens distortion. That pinhole spans 64.7 x 58.9 deg;
#: with the distortion the same calibration spans 73.1 x 65.7 deg, the spec's 75 x 65: the simulated image is
#: an undistorted real frame at its own focal length, its outer corners cropped.
AZURE_KINECT_NFOV_UNBINNED = replace(
    KINECT_V2, name="azure_kinect_nfov_unbinned", intrinsics=Intrinsics(504.608, 504.733, 332.781, 348.830, 640, 576),
    near_m=0.5, far_m=3.86)
#: WFOV 2x2 binned, 512x512, 0.25-2.88 m. The device is a fisheye (120 x 120 deg); a pinhole of the real focal
#: length (252 px) would span only 91 deg, so the focal length is chosen to span the full 120 deg:
#: f = 256 / tan(60 deg) = 147.8 px, principal point at the centre. Cost: the centre is sampled 1.7x coarser
#: than on the device and the edges finer.
AZURE_KINECT_WFOV_BINNED = replace(
    KINECT_V2, name="azure_kinect_wfov_binned", intrinsics=Intrinsics(147.802, 147.802, 255.5, 255.5, 512, 512),
    near_m=0.25, far_m=2.88)
#: Intel RealSense D435 (active IR stereo, left imager as reference), depth 848x480, rectified (so pinhole is
#: exact): f = 424 / tan(87 deg / 2) = 446.8 px (87.0 x 56.5 deg; nominal 87 x 58). RMS error of Intel's
#: "Tuning depth cameras for best performance": z^2 * 0.08 / (f * 0.050 m) = 3.58e-3 z^2 (3.6 mm at 1 m,
#: 32 mm at 3 m), no incidence-angle term. The subpixel disparity steps are finer than that noise and are left
#: out. Stereo occlusion: points the right imager (50 mm along +x) cannot see have no depth, the projector
#: shadow's geometry with the baseline. Range: 0.3 m (Intel's ideal range starts there; the hardware min-Z at
#: this resolution is nearer) to 3.0 m (our choice: the ideal range's end, where the RMS error is 1.1 % of the
#: distance; the camera itself reports much further, ever noisier). Lateral noise, edges and dropout as Kinect v1.
REALSENSE_D435 = SensorModel(
    "realsense_d435", Intrinsics(446.803, 446.803, 423.5, 239.5, 848, 480),
    axial=AxialNoise(0.0, 0.0, 0.08 / (446.803 * 0.050), 0.0, 0.0, 0.0), disparity=None,
    shadow=ProjectorShadow(baseline_m=0.050), near_m=0.3, far_m=3.0)

#: Every preset by name, in this order: the Kinects by age, then the RealSense. Scenario files name them.
SENSOR_PRESETS: dict[str, SensorModel] = {
    model.name: model
    for model in (KINECT_V1, KINECT_V2, AZURE_KINECT_NFOV_UNBINNED, AZURE_KINECT_WFOV_BINNED, REALSENSE_D435)
}
