"""Online calibration of the wheel odometry: its heading drift per metre driven, and its heading noise.

Wheels of slightly different diameters make a differential drive turn by a steady
amount per metre driven (Borenstein and Feng's systematic error E_d; Kümmerle et al.
2011 estimate such odometry parameters with the map). Random noise averages out
between loop closures, a drift does not: 0.2° per metre is 10° over a 50 m stretch
without a loop. Wherever the scans pin the heading, the scan match between two
keyframes measures the heading the wheels missed, so those differences give a
weighted least-squares estimate of the drift, which then corrects every later
odometry sample, above all where scan matching is weak or fails.

Model, per odometry increment with chord length ``d`` and rotation ``θ``: the true
rotation is ``θ + drift · d``. It is fitted on the increments between keyframes and
applied to each odometry sample as it arrives (``apply``). The estimate starts from a
zero-mean Gaussian prior, so it moves only once the evidence outweighs it (after some
25–50 m of path at the default noise models), and a difference beyond ``gate``
standard deviations of the current prediction (a wrong match, a slipping wheel) is
left out and counted.
A drift per radian turned (a wrong wheel base) is not estimated: on MIT's real
odometry it made the map less consistent (docs/accuracy.md).

The same pairs say how far the wheels' heading errs once the drift is removed, so the odometry
factors' heading variance is scaled to it (``HeadingNoise``). The configured model has to fit any
robot, and the wheels differ: MIT's real ones err about as the model says (a learnt variance scale
of 0.83), the semi-synthetic logs' by a tenth to a sixth of its σ (0.01–0.03 in variance). The scale is
held within ``heading_noise_bounds``: trusted further, the wheels pull against the loop closures
(docs/accuracy.md, "Wheels and odometry weighting"), and the translation's scale is not learnt for
the same reason.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from common.types import Pose2


class OdometryCalibrationConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(True, description="estimate the odometry's heading drift per metre and remove it (and, "
                          "with heading_noise, scale its heading noise)")
    prior_sigma: float = Field(0.01, gt=0, description="prior standard deviation of the heading drift [rad/m]")
    gate: float = Field(3.0, gt=0, description="a match differing from the corrected odometry by more than this "
                        "many standard deviations is left out of the estimate")
    max_step: float = Field(5.0, gt=0, description="an odometry step longer than this between two samples is a jump "
                            "(a reset, a glitch), not driving: it is passed on uncorrected and counted [m]")
    heading_noise: bool = Field(True, description="scale the odometry model's heading variance to the wheels' "
                                "disagreement with the scan matches")
    heading_noise_bounds: tuple[float, float] = Field(
        (0.25, 4.0), description="least and largest heading variance scale: the wheels are trusted at most twice and "
        "at least half as much (in σ) as the model says"
    )
    heading_noise_window: int = Field(400, ge=1, description="the heading scale is fitted to the last this-many pairs")
    heading_noise_min_pairs: int = Field(30, ge=1, description="pairs before the heading scale moves from 1")

    @model_validator(mode="after")
    def _ordered(self) -> OdometryCalibrationConfig:
        low, high = self.heading_noise_bounds
        if not 0 < low <= high:
            raise ValueError("odometry_calibration.heading_noise_bounds must be 0 < least <= largest")
        return self


class HeadingDrift:
    """Weighted least squares of the drift over (odometry increment, scan-matched increment) pairs.

    Invariant: ``drift`` is the posterior mean given the prior and every pair taken so far.
    """

    def __init__(self, config: OdometryCalibrationConfig) -> None:
        self.config = config
        self._information = config.prior_sigma**-2
        self._weighted_sum = 0.0
        self._last: tuple[Pose2, Pose2] | None = None  # the last raw odometry pose and its corrected one
        self.samples = 0
        self.gated = 0
        self.jumps = 0

    @property
    def drift(self) -> float:
        """The current estimate [rad/m]: add ``drift · d`` to an increment's rotation."""
        return self._weighted_sum / self._information

    @property
    def sigma(self) -> float:
        """Standard deviation of ``drift`` [rad/m]."""
        return self._information**-0.5

    def correct(self, increment: Pose2) -> Pose2:
        """``increment`` with the estimated drift removed (unchanged when disabled)."""
        if not self.config.enabled:
            return increment
        d = math.hypot(increment.x, increment.y)
        return Pose2(increment.x, increment.y, increment.theta + self.drift * d)

    def apply(self, pose: Pose2) -> Pose2:
        """The next raw odometry pose as the corrected stream has it: the step from the previous raw pose,
        corrected, composed onto the previous corrected pose. Correcting every odometry sample, not the
        increment between two keyframes, keeps a long increment right: along a curved path the drift
        accrues per metre of path, not of chord, and it turns the translation too."""
        if not self.config.enabled:
            return pose
        if self._last is None:
            corrected = pose
        else:
            step = self._last[0].between(pose)
            jump = math.hypot(step.x, step.y) > self.config.max_step
            self.jumps += jump
            corrected = self._last[1].compose(step if jump else self.correct(step))
        self._last = (pose, corrected)
        return corrected

    def observe(self, increment: Pose2, matched: Pose2, sigma: float) -> None:
        """Take one raw odometry ``increment`` against the scan-matched one between the same keyframes;
        ``sigma`` [rad] is the standard deviation of their heading difference (odometry's and the match's)."""
        if not self.config.enabled or not (math.isfinite(sigma) and sigma > 0):
            return
        d = math.hypot(increment.x, increment.y)
        difference = math.remainder(matched.theta - increment.theta, math.tau)
        if not math.isfinite(difference):
            return
        if abs(difference - self.drift * d) > self.config.gate * math.hypot(sigma, self.sigma * d):
            self.gated += 1
            return
        weight = sigma**-2
        self._information += weight * d * d
        self._weighted_sum += weight * d * difference
        self.samples += 1

    def summary(self) -> dict:
        return {
            "enabled": self.config.enabled,
            "heading_drift_deg_per_m": round(math.degrees(self.drift), 5),
            "heading_drift_sigma_deg_per_m": round(math.degrees(self.sigma), 5),
            "pairs_used": self.samples,
            "pairs_gated": self.gated,
            "jumps_left_uncorrected": self.jumps,
        }


_CHI2_1_MEDIAN = 0.454936  # median of a χ² with one degree of freedom
_REFIT_EVERY = 10  # pairs between two fits of the heading scale


class HeadingNoise:
    """The variance scale of the odometry model's heading noise, from (odometry increment, scan-matched
    increment) pairs.

    Their heading difference ``r`` is the sum of the wheels' and the match's errors, so the wheels' variance is
    at most ``r``'s: the scale is the median of ``r² / σ²`` (``σ`` the model's heading standard deviation) over
    the last ``heading_noise_window`` pairs, over a χ²₁'s median, within ``heading_noise_bounds``. A median,
    so up to half the pairs (wrong matches, a slipping wheel) may be arbitrarily wrong.

    Invariant: ``scale`` is the fit at the last refit, or 1 before ``heading_noise_min_pairs`` pairs.
    """

    def __init__(self, config: OdometryCalibrationConfig) -> None:
        self.config = config
        self._ratios: deque[float] = deque(maxlen=config.heading_noise_window)
        self.scale = 1.0
        self.samples = 0

    def sigmas(self, model: np.ndarray) -> np.ndarray:
        """The model's standard deviations (x, y, theta), the heading's scaled."""
        return np.asarray(model, float) * np.array([1.0, 1.0, math.sqrt(self.scale)])

    def observe(self, increment: Pose2, matched: Pose2, model_sigma: float) -> None:
        """Take one odometry ``increment`` (its drift removed) against the scan-matched one between the same
        keyframes; ``model_sigma`` [rad] is the model's heading standard deviation of that increment."""
        cfg = self.config
        if not (cfg.enabled and cfg.heading_noise and model_sigma > 0):
            return
        ratio = (math.remainder(matched.theta - increment.theta, math.tau) / model_sigma) ** 2
        if not math.isfinite(ratio):
            return
        self._ratios.append(ratio)
        self.samples += 1
        if self.samples >= cfg.heading_noise_min_pairs and self.samples % _REFIT_EVERY == 0:
            low, high = cfg.heading_noise_bounds
            self.scale = min(max(float(np.median(self._ratios)) / _CHI2_1_MEDIAN, low), high)

    def summary(self) -> dict:
        return {"heading_variance_scale": round(self.scale, 4), "heading_noise_pairs": self.samples}
