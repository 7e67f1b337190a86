"""From captured static poses to a calibration with a verdict: the fit, the gyro bias, and
every reason not to trust it, each with what to do about it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handfuse_app.calibration.fit import (AXIS6, FROSIO9, N_PARAMS, FitResult,
                                          fit_accelerometer, parameter_sigma)
from handfuse_app.calibration.poses import angle_deg
from profiles.calibration import ImuCalibration
from profiles.schema import gyro_bias_problem, offset_problem, scale_problem

#: RMS of |a| - 1 g over the pose means after the fit; more means a pose moved or the
#: model does not describe the sensor.
MAX_RESIDUAL_MG = 3.0
#: geometry_condition_number above this: the poses are too alike to pin every parameter.
MAX_CONDITION_NUMBER = 30.0
#: Expected 1-sigma offset error from the readings' noise; above this the captures are too
#: short or too shaky (with exactly nine poses the residual is always ~0 and cannot tell).
MAX_OFFSET_SIGMA_MG = 0.5

MODEL_NAMES = {FROSIO9: "Frosio 9-parameter (offset + symmetric S)",
               AXIS6: "six-parameter (offset + scale per axis)"}


@dataclass(frozen=True)
class PoseCapture:
    """One static pose: the mean readings over the samples taken."""

    acc_mean_g: np.ndarray  # (3,)
    gyro_mean_dps: np.ndarray  # (3,)
    samples: int
    t_start_s: float = float("nan")
    t_stop_s: float = float("nan")
    acc_std_g: np.ndarray | None = None  # (3,) spread of the readings, for the noise check

    @property
    def mean_sigma_g(self) -> float:
        """Standard error of the mean reading (largest axis); 0 when the spread is unknown."""
        if self.acc_std_g is None:
            return 0.0
        return float(np.max(self.acc_std_g) / np.sqrt(max(1, self.samples)))

    @property
    def up(self) -> np.ndarray:
        return self.acc_mean_g / np.linalg.norm(self.acc_mean_g)


@dataclass(frozen=True)
class CalibrationOutcome:
    fit: FitResult
    gyro_bias_dps: np.ndarray | None  # None: gyro units unknown, not calibrated
    min_separation_deg: float
    problems: tuple[str, ...]  # empty when the calibration can be saved
    offset_sigma_mg: float = float("nan")  # expected 1-sigma errors from the noise
    scale_sigma: float = float("nan")

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def calibration(self) -> ImuCalibration:
        bias = np.zeros(3) if self.gyro_bias_dps is None else self.gyro_bias_dps
        return ImuCalibration(self.fit.offset_g.copy(), self.fit.scale.copy(), bias.copy())

    def report_lines(self) -> list[str]:
        fit = self.fit
        cond = "inf" if not np.isfinite(fit.condition_number) else f"{fit.condition_number:.1f}"
        lines = [
            f"fit: {MODEL_NAMES[fit.model]} on {fit.poses} poses"
            + ("" if fit.converged else " (did NOT converge)"),
            f"residual of |a| - 1 g: {fit.residual_before_mg:.2f} mg RMS before, "
            f"{fit.residual_after_mg:.3f} mg RMS after"
            + (" (as many poses as unknowns: ~0 by construction)"
               if fit.poses == N_PARAMS[fit.model] else ""),
            f"pose conditioning: {cond} (good below {MAX_CONDITION_NUMBER:.0f}); closest two "
            f"poses {self.min_separation_deg:.0f} deg apart",
            "offset_g: " + _vector(fit.offset_g, "{:+.5f}"),
            "scale S:  " + "  ".join(_vector(row, "{:+.5f}") for row in fit.scale),
        ]
        if np.isfinite(self.offset_sigma_mg):
            lines.insert(3, f"expected error from the noise (1 sigma): offset "
                            f"{self.offset_sigma_mg:.3f} mg, S {self.scale_sigma:.5f}")
        if self.gyro_bias_dps is None:
            lines.append("gyro bias: not calibrated (gyroscope units unknown)")
        else:
            lines.append("gyro bias_dps: " + _vector(self.gyro_bias_dps, "{:+.4f}"))
        return lines


def _vector(values, fmt: str) -> str:
    return "[" + ", ".join(fmt.format(v) for v in values) + "]"


def min_separation_deg(ups: list[np.ndarray]) -> float:
    angles = [angle_deg(a, b) for i, a in enumerate(ups) for b in ups[i + 1:]]
    return float(min(angles)) if angles else float("inf")


def gyro_bias_dps(captures: list[PoseCapture]) -> np.ndarray:
    """Mean gyro reading over every static sample (the thesis uses 200 samples)."""
    weights = np.array([c.samples for c in captures], float)
    means = np.array([c.gyro_mean_dps for c in captures])
    return (weights[:, None] * means).sum(axis=0) / weights.sum()


def _residual_problem(fit: FitResult, acc_means_g: np.ndarray) -> str:
    """Why the residual is too high. A model without cross-axis terms misses on a sensor
    that has them however still the poses were; where the full model fits the same poses,
    blaming a moved pose sent the user to redo a good calibration."""
    above = f"residual {fit.residual_after_mg:.1f} mg RMS is above {MAX_RESIDUAL_MG:.0f} mg"
    poses = len(acc_means_g)
    if fit.model != FROSIO9 and poses >= N_PARAMS[FROSIO9]:
        full = fit_accelerometer(acc_means_g, model=FROSIO9)
        if full.converged and full.residual_after_mg <= MAX_RESIDUAL_MG and \
                full.condition_number < MAX_CONDITION_NUMBER:
            if poses > N_PARAMS[FROSIO9]:
                return (f"{above} with --model {fit.model}, which has no cross-axis terms; "
                        f"the full model ({FROSIO9}) fits these poses to "
                        f"{full.residual_after_mg:.2f} mg: leave --model out")
            # as many poses as its unknowns: the full model fits them exactly whatever they
            # are, so its residual cannot rule out a moved pose
            return (f"{above} with --model {fit.model}, which has no cross-axis terms: the "
                    "sensor's cross-axis error, or a pose that moved; leave --model out for "
                    f"the full model ({FROSIO9}), which has them (it fits nine poses exactly, "
                    "so more poses would tell which)")
    return (f"{above}: a pose probably moved while it was captured; redo the calibration "
            "on a steady surface")


def assess(captures: list[PoseCapture], *, model: str = FROSIO9,
           gyro_calibrated: bool = True) -> CalibrationOutcome:
    """Fit ``model`` to the captures and list what is wrong with the result."""
    if len(captures) < N_PARAMS[model]:
        raise ValueError(f"{model} needs {N_PARAMS[model]} poses, got {len(captures)}")
    fit = fit_accelerometer(np.array([c.acc_mean_g for c in captures]), model=model)
    bias = gyro_bias_dps(captures) if gyro_calibrated else None
    separation = min_separation_deg([c.up for c in captures])
    offset_sigma_mg = scale_sigma = float("nan")
    if all(c.acc_std_g is not None for c in captures):
        offset_sigma_g, scale_sigma = parameter_sigma(
            fit, np.array([c.acc_mean_g for c in captures]),
            np.array([c.mean_sigma_g for c in captures]))
        offset_sigma_mg = 1000.0 * offset_sigma_g
    problems = []
    if not fit.converged:
        problems.append("the fit did not converge: redo the poses, holding each one still")
    if fit.residual_after_mg > MAX_RESIDUAL_MG:
        problems.append(_residual_problem(fit, np.array([c.acc_mean_g for c in captures])))
    if not fit.condition_number < MAX_CONDITION_NUMBER:
        problems.append("the poses are too alike to determine every parameter "
                        f"(conditioning {fit.condition_number:.1f}, closest poses "
                        f"{separation:.0f} deg apart): follow the pose instructions, "
                        "including the tilted ones")
    if offset_sigma_mg > MAX_OFFSET_SIGMA_MG:
        problems.append(f"the readings are too noisy for this fit (expected offset error "
                        f"{offset_sigma_mg:.2f} mg): put the sensor on a steady surface, "
                        "away from vibration, or capture longer (--capture-s)")
    for what, problem in (("scale S", scale_problem(fit.scale)),
                          ("offset", offset_problem(fit.offset_g)),
                          ("gyro bias", None if bias is None else gyro_bias_problem(bias))):
        if problem:
            problems.append(f"{what} {problem}: check the sensor's units and redo the poses")
    return CalibrationOutcome(fit=fit, gyro_bias_dps=bias, min_separation_deg=separation,
                              problems=tuple(problems), offset_sigma_mg=offset_sigma_mg,
                              scale_sigma=scale_sigma)
