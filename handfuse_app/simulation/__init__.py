"""Simulated sessions with ground truth: the path, the sensors, and the files on disk."""

from handfuse_app.simulation.files import (load_session_dir, read_truth_csv, write_session_dir,
                                           write_truth_csv)
from handfuse_app.simulation.session import (GRAVITY_M_S2, PLANES, SHAPES, kinect_from_earth,
                                             simulate_session, true_calibration)

__all__ = ["simulate_session", "write_session_dir", "load_session_dir", "read_truth_csv",
           "write_truth_csv", "kinect_from_earth", "true_calibration", "GRAVITY_M_S2", "SHAPES",
           "PLANES"]
