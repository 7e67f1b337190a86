"""``replay://FILE?speed=1[&stream=imu|kinect][&loop=1]``: recorded data through the live path.

FILE is a session ``.xdf``, a directory with ``imu.csv`` / ``kinect.csv`` (or one of those
files: the pair in its directory plays), any other interchange CSV (played as the stream
asked for: an imu.csv's columns, or a kinect.csv's with ``stream=kinect``), or a UTD-MHAD
``*_inertial.mat`` (its ``*_skeleton.mat`` is found next to it, or given as
``skeleton=PATH``). ``speed`` paces the playback (2 = twice real time, 0 = as fast
as possible); the recorded spacing of the samples is kept either way.
``replay://rel/path.xdf`` is relative to the working directory, ``replay:///abs/path.xdf``
absolute.
"""

from __future__ import annotations

from pathlib import Path

from drivers.base import DriverUrl
from drivers.playback import RecordingPlayer
from handfuse_app.errors import UsageError


# a CSV of these names plays with its sibling: the IMU and the Kinect of one session
_PAIR_NAMES = ("imu.csv", "kinect.csv")


class ReplayDriver(RecordingPlayer):
    schemes = ("replay",)

    def __init__(self, url: DriverUrl):
        super().__init__(url)
        text = url.netloc + url.path
        if not text:
            raise UsageError(f"device URL '{url.text}' names no file (e.g. replay://session.xdf)")
        self.path = Path(text)
        self.skeleton = url.param("skeleton", None, str)
        self.warnings: tuple = ()  # what the user should know about the file, once open

    def _load(self):
        path = self.path
        if not path.exists():
            raise UsageError(f"{self.url.text}: {path} does not exist")
        name = path.name.lower()
        if name.endswith(".mat"):
            return self._load_utd(path)
        if path.is_file() and name in _PAIR_NAMES:
            path = path.parent  # the IMU and the Kinect of one session, as a directory plays
        elif path.is_file() and name.endswith(".csv"):
            # the file itself: its directory was read instead, and blamed ("has neither
            # imu.csv nor kinect.csv") for an empty.csv beside them
            return self._load_csv(path)
        elif path.is_file() and not name.endswith((".xdf", ".xdfz")):
            raise UsageError(f"{self.url.text}: {path} is not a file replay plays (a "
                             "session .xdf, an interchange .csv, a UTD-MHAD *_inertial.mat, "
                             "or a directory with imu.csv / kinect.csv)")
        from handfuse_app.inputs import load_recording_path
        return load_recording_path(path)

    def _load_csv(self, path: Path):
        """One interchange CSV as the stream asked for; its reader names what is wrong with
        it (empty, only a header, a bad row or column)."""
        from handfuse_app import interchange
        from handfuse_app.samples import Recording

        if self.stream == "kinect":
            return Recording(None, interchange.read_kinect_csv(path), name=path.stem)
        return Recording(interchange.read_imu_csv(path), None, name=path.stem)

    def _source_text(self) -> str:
        return str(self.path)

    def open(self) -> None:
        super().open()
        from handfuse_app.inputs import session_file_warnings

        # a damaged or cut-off file plays what could be read: the recording says so
        self.warnings = tuple(session_file_warnings(self.recording))

    def _load_utd(self, inertial: Path):
        from handfuse_app.utd_mhad import load_utd
        if self.skeleton:
            skeleton = Path(self.skeleton)
        elif "inertial" in inertial.name:
            skeleton = inertial.with_name(inertial.name.replace("inertial", "skeleton"))
        else:
            raise UsageError(f"{self.url.text}: give the skeleton file as ?skeleton=PATH")
        if not skeleton.exists():
            raise UsageError(f"{self.url.text}: UTD-MHAD skeleton {skeleton} does not exist")
        return load_utd(inertial, skeleton)

    @property
    def info(self) -> dict:
        out = super().info
        out.update(device=f"replay of {self.path.name}", file=str(self.path))
        if self.stream == "kinect":
            out.setdefault("joint", "WristRight")
        if self._data is not None:
            out.update(self._recorded_identity())
        return out

    def _recorded_identity(self) -> dict:
        """Who recorded the stream being played, as a live device names itself: the IMU
        board's ``serial`` (which profiles file a calibration under, and the recorder
        stores as the stream's source_id) and the recorded stream's ``source_id``. Without
        them a replayed board was 'unknown' to calibrate and its source_id the URL."""
        from profiles.store import recording_serial

        meta = self.recording.meta or {}
        out = {}
        header = _stream_header(meta, _XDF_TYPES[self.stream], self._data.source)
        if header.get("source_id"):
            out["source_id"] = str(header["source_id"])
        serial = recording_serial(meta) if self.stream == "imu" else None
        if serial:
            out["serial"] = serial
        return out


#: the XDF stream type each stream a replay plays comes from
_XDF_TYPES = {"imu": "IMU", "kinect": "Mocap"}


def _stream_header(meta: dict, xdf_type: str, name: str) -> dict:
    """The header of a session file's stream of this type and name ({} where the recording
    is no session file, as an interchange CSV pair)."""
    for stream in meta.get("streams") or ():
        header = stream.get("header") or {}
        if stream.get("type") == xdf_type and str(header.get("name")) == name:
            return header
    return {}
