"""Calibration poses found in a recording: its static segments, one per distinct pose."""

from __future__ import annotations

from dataclasses import dataclass

from handfuse_app.calibration.assess import PoseCapture
from handfuse_app.calibration.poses import MIN_POSE_SEPARATION_DEG, closest_pose
from handfuse_app.calibration.static import Stillness, find_static_segments
from handfuse_app.samples import ImuStream


@dataclass(frozen=True)
class FoundPoses:
    captures: list[PoseCapture]  # in time order
    segments: int  # static segments found
    duplicates: int  # segments dropped as too close to a longer one


def poses_from_recording(imu: ImuStream, *, stillness: Stillness = Stillness(),
                         min_duration_s: float = 1.0,
                         gyro_std_threshold: float | None = None) -> FoundPoses:
    """Static segments as poses. Segments within MIN_POSE_SEPARATION_DEG of a longer one
    are the same pose again (e.g. the rest before a rotation) and are dropped, so that no
    orientation counts twice."""
    segments = find_static_segments(imu, stillness=stillness, min_duration_s=min_duration_s,
                                    gyro_std_threshold=gyro_std_threshold)
    kept = []
    for seg in sorted(segments, key=lambda s: -s.samples):
        near = closest_pose(seg.acc_mean_g, [k.acc_mean_g for k in kept])
        if near is None or near[1] >= MIN_POSE_SEPARATION_DEG:
            kept.append(seg)
    kept.sort(key=lambda s: s.start)
    captures = [PoseCapture(acc_mean_g=s.acc_mean_g, gyro_mean_dps=s.gyro_mean_dps,
                            samples=s.samples, t_start_s=s.t_start_s, t_stop_s=s.t_stop_s,
                            acc_std_g=s.acc_std_g)
                for s in kept]
    return FoundPoses(captures=captures, segments=len(segments),
                      duplicates=len(segments) - len(kept))

