"""The end of a calibration, shared by the wizard and ``--from``: choose the model, fit,
report, and save only when the fit is good and the user agrees."""

from __future__ import annotations

from typing import Callable

from handfuse_app.calibration.assess import (MAX_CONDITION_NUMBER, MODEL_NAMES, PoseCapture,
                                             assess)
from handfuse_app.calibration.console import Console
from handfuse_app.calibration.fit import AXIS6, FROSIO9, N_PARAMS, geometry_condition_number
from handfuse_app.errors import DataError
from profiles.schema import CalibrationRecord, utc_now_iso

AUTO = "auto"
MODEL_CHOICES = (AUTO, FROSIO9, AXIS6)
#: Exit status when nothing was saved (bad fit, declined, quit).
NOT_SAVED = 1


def choose_model(captures: list[PoseCapture], *, requested: str, console: Console,
                 assume_yes: bool, source: str) -> str | None:
    """The model to fit, None when the user declines the fallback."""
    n = len(captures)
    if n < N_PARAMS[AXIS6] or (requested == FROSIO9 and n < N_PARAMS[FROSIO9]):
        need = N_PARAMS[FROSIO9 if requested == FROSIO9 else AXIS6]
        raise DataError(f"{source}: found {n} distinct static pose(s); the fit needs at least "
                        f"{need} (hold each orientation still for a few seconds)")
    if requested != AUTO:
        return requested
    ups = [c.up for c in captures]
    if n >= N_PARAMS[FROSIO9] and geometry_condition_number(ups) < MAX_CONDITION_NUMBER:
        return FROSIO9
    why = (f"{n} poses cannot determine the full {MODEL_NAMES[FROSIO9]} model"
           if n < N_PARAMS[FROSIO9] else
           f"these {n} poses are too alike to determine the full {MODEL_NAMES[FROSIO9]} model")
    console.say(f"{why}: it needs at least nine well-spread orientations, including tilted "
                "ones, to find the cross-axis terms.")
    console.say(f"A {MODEL_NAMES[AXIS6]} fit can be made instead.")
    if console.confirm("Use the six-parameter fit?", assume_yes=assume_yes):
        return AXIS6
    console.say("Nothing saved.")
    return None


def conclude(captures: list[PoseCapture], *, console: Console, requested_model: str,
             gyro_calibrated: bool, source: str, profile: str, serial: str,
             save: Callable[[CalibrationRecord], str], assume_yes: bool = False) -> int:
    """Fit, report and (after asking) save; the command's exit status."""
    model = choose_model(captures, requested=requested_model, console=console,
                         assume_yes=assume_yes, source=source)
    if model is None:
        return NOT_SAVED
    outcome = assess(captures, model=model, gyro_calibrated=gyro_calibrated)
    for line in outcome.report_lines():
        console.say("  " + line)
    if not outcome.ok:
        console.say("This calibration is NOT saved:")
        for problem in outcome.problems:
            console.say(f"  - {problem}")
        return NOT_SAVED
    if not console.confirm(f"Save this calibration to profile '{profile}' for device "
                           f"'{serial}'?", assume_yes=assume_yes):
        console.say("Nothing saved.")
        return NOT_SAVED
    fit = outcome.fit
    record = CalibrationRecord(date=utc_now_iso(), calibration=outcome.calibration,
                               model=model, poses=fit.poses,
                               residual_mg=fit.residual_after_mg,
                               residual_before_mg=fit.residual_before_mg, source=source)
    path = save(record)
    console.say(f"Saved to {path}.")
    return 0
