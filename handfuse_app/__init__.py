"""handfuse: handwriting capture from a wrist-worn IMU fused with a Kinect wrist track."""

__version__ = "0.1.0"
