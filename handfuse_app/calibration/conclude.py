"""The end of a calibration, shared by the wizard and ``--from``: choose the model, fit,
report, and save only when the fit is good and the user agrees.

Poses that cannot support a fit are a problem with the input: DataError (exit 2), one
line saying what is missing and what to do, after the report that explains it. Only the
user declining to save a good fit is "nothing saved" (exit 1)."""

from __future__ import annotations

from typing import Callable

from handfuse_app.calibration.assess import (MAX_CONDITION_NUMBER, MODEL_NAMES, PoseCapture,
                                             assess)
from handfuse_app.calibration.console import Console
from handfuse_app.calibration.fit import AXIS6, FROSIO9, N_PARAMS, geometry_condition_number
from handfuse_app.errors import DataError
from handfuse_app.report import count
from profiles.schema import CalibrationRecord, utc_now_iso

AUTO = "auto"
MODEL_CHOICES = (AUTO, FROSIO9, AXIS6)
#: Exit status when the user declined to save a good fit (or quit the wizard).
NOT_SAVED = 1


def choose_model(captures: list[PoseCapture], *, requested: str, console: Console,
                 assume_yes: bool, source: str) -> str:
    """The model to fit; DataError when the poses support none the user accepts."""
    n = len(captures)
    if n < N_PARAMS[AXIS6] or (requested == FROSIO9 and n < N_PARAMS[FROSIO9]):
        need = N_PARAMS[FROSIO9 if requested == FROSIO9 else AXIS6]
        raise DataError(f"{source}: found {count(n, 'distinct static pose')}; the fit needs "
                        f"at least {need} (hold each orientation still for a few seconds)")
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
    raise DataError(f"{source}: {why}, and the {MODEL_NAMES[AXIS6]} fit was not accepted; "
                    "nothing saved (record nine or more well-spread poses, tilted ones "
                    "among them, or accept the smaller fit with --model axis6 or --yes)")


def conclude(captures: list[PoseCapture], *, console: Console, requested_model: str,
             gyro_calibrated: bool, source: str, profile: str, serial: str,
             save: Callable[[CalibrationRecord], str], assume_yes: bool = False) -> int:
    """Fit, report and (after asking) save; the command's exit status."""
    model = choose_model(captures, requested=requested_model, console=console,
                         assume_yes=assume_yes, source=source)
    outcome = assess(captures, model=model, gyro_calibrated=gyro_calibrated)
    for line in outcome.report_lines():
        console.say("  " + line)
    if not outcome.ok:
        console.say("This calibration is NOT saved:")
        for problem in outcome.problems:
            console.say(f"  - {problem}")
        more = len(outcome.problems) - 1
        raise DataError(f"{source}: calibration not saved: {outcome.problems[0]}"
                        + (f" (and {count(more, 'more problem')}, listed above)" if more else ""))
    if not console.confirm(f"Save this calibration to profile '{profile}' for device "
                           f"'{serial}'?", assume_yes=assume_yes):
        # no answer and no terminal (a script): say how it would save, as profile delete does
        unanswered = not console.interactive and not console.last_answer
        console.say("Nothing saved: no terminal to ask at; add --yes to save without asking."
                    if unanswered else "Nothing saved.")
        return NOT_SAVED
    fit = outcome.fit
    record = CalibrationRecord(date=utc_now_iso(), calibration=outcome.calibration,
                               model=model, poses=fit.poses,
                               residual_mg=fit.residual_after_mg,
                               residual_before_mg=fit.residual_before_mg, source=source)
    path = save(record)
    console.say(f"Saved to {path}.")
    return 0
