"""Recording readers: one entry point for every event format, IMU and calibration files.

* :func:`open_recording` detects the format from the file's content (overridable):
  AEDAT4 magic ``#!AER-DAT4.0`` -> ``aedat4``; a ``%`` header naming EVT 2.0 / 3.0 ->
  ``evt2`` / ``evt3``; text whose first data line starts with an integer -> ``dissertation``
  (``t_us x y p``), with a decimal number -> ``rpg`` (``t[s] x y p``); a folder holding
  ``events.txt`` -> an RPG folder (its imu.txt and calib.txt feed ``imu()`` and ``camera()``).
* :func:`read_imu` reads the dissertation's ``imu_data.csv``, RPG's ``imu.txt`` or the IMU
  embedded in an AEDAT4 file; gyro in rad/s, timestamps on the file's clock plus an explicit
  ``time_offset_us``.
* :func:`read_calib` reads RPG's ``calib.txt``.

Every reader streams :class:`EventChunk` s with per-event origins (line or byte); bad input is
an :class:`~evcollide.host.errors.InputError` naming the file and the line or byte.
"""

from __future__ import annotations

from pathlib import Path

from evcollide.golden.types import Imu
from evcollide.host.errors import InputError
from evcollide.host.readers.aedat4 import AEDAT4_MAGIC, Aedat4Recording
from evcollide.host.readers.aedat_legacy import (
    CHIP_SIZES, AedatLegacyRecording, sniff_aedat_legacy,
)
from evcollide.host.readers.base import DEFAULT_CHUNK_EVENTS, EventChunk, Recording
from evcollide.host.readers.evt import (
    DecodeCounters, Evt2State, Evt3State, RawRecording, decode_evt2, decode_evt3,
    read_raw_header,
)
from evcollide.host.readers.faery_formats import ES_MAGIC, FaeryRecording, sniff_faery
from evcollide.host.readers.hdf5 import Hdf5Recording, is_hdf5
from evcollide.host.readers.rosbag import ROSBAG1_MAGIC, RosbagRecording, is_rosbag
from evcollide.host.readers.text import (
    RpgFolderRecording, TextRecording, read_calib, read_imu_text, sniff_text,
)

__all__ = [
    "FORMATS", "detect_format", "open_recording", "read_imu", "read_calib",
    "Recording", "EventChunk", "DEFAULT_CHUNK_EVENTS",
    "TextRecording", "RpgFolderRecording", "Aedat4Recording", "RawRecording",
    "decode_evt2", "decode_evt3", "Evt2State", "Evt3State", "DecodeCounters",
    "RosbagRecording", "AedatLegacyRecording", "CHIP_SIZES", "FaeryRecording", "Hdf5Recording",
]

FORMATS = ("dissertation", "rpg", "aedat4", "aedat2", "aedat3", "evt2", "evt3", "evt21", "dat",
           "es", "hdf5", "rosbag")


def detect_format(path: str | Path) -> str:
    """The format of ``path`` from its content (see the module docstring); InputError naming
    the file when it cannot be told. A folder is ``rpg`` when it holds events.txt."""
    path = Path(path)
    if path.is_dir():
        if (path / "events.txt").is_file():
            return "rpg"
        if is_rosbag(path):
            return "rosbag"
        raise InputError(f"{path}: folder has no events.txt (RPG) or metadata.yaml (ROS 2 bag)")
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    with open(path, "rb") as f:
        head = f.read(len(AEDAT4_MAGIC))
    if not head:
        raise InputError(f"{path}: file is empty")
    if head.startswith(AEDAT4_MAGIC[:12]):
        return "aedat4"
    legacy = sniff_aedat_legacy(head)
    if legacy is not None:
        return legacy
    if head.startswith(b"#!AER-DAT"):
        AedatLegacyRecording(path)              # raises: names the unsupported version
    if head.startswith(ROSBAG1_MAGIC[:len(head)]) and is_rosbag(path):
        return "rosbag"
    if head.startswith(ES_MAGIC[:len(head)]) and sniff_faery(path) == "es":
        return "es"
    if is_hdf5(path):
        return "hdf5"
    if head.startswith(b"%"):
        other = sniff_faery(path)               # EVT 2.1 RAW or Prophesee DAT
        if other is not None:
            return other
        hdr = read_raw_header(path)
        if hdr.format is None:
            raise InputError(f"{path}: RAW header names no event format ('% evt 2.0', "
                             f"'% evt 3.0' or '% format EVT3'); give the format")
        if hdr.format not in ("evt2", "evt3"):
            raise InputError(f"{path}: RAW format {hdr.format!r} is not supported "
                             f"(evt2, evt21, evt3)")
        return hdr.format
    kind, line, tokens = sniff_text(path, header=True)
    if kind is not None:
        return kind
    if path.suffix.lower() == ".raw":
        raise InputError(f"{path}: RAW file has no '%' header; give the format (evt2 or evt3)")
    if line is not None:
        raise InputError.at(path, line, f"expected 4 numbers (t x y p), got "
                                        f"{' '.join(t.decode('latin-1') for t in tokens)!r}")
    if tokens == [] and _is_text(path):
        raise InputError(f"{path}: no events (only comments and blank lines)")
    raise InputError(f"{path}: unknown format (not AEDAT, RAW or DAT with a '%' header, Event "
                     f"Stream, HDF5, a ROS bag, or text 't x y p'); formats: "
                     f"{', '.join(FORMATS)}")


def _is_text(path: Path) -> bool:
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    return b"\0" not in head and all(c >= 0x20 or c in (9, 10, 13) for c in head)


def open_recording(path: str | Path, fmt: str | None = None, topic: str | None = None,
                   sensor: str | None = None) -> Recording:
    """Open a recording; ``fmt`` (one of :data:`FORMATS`) overrides detection; ``topic``:
    the event topic of a ROS bag (default: its first event topic); ``sensor`` (a key of
    :data:`CHIP_SIZES`): the sensor of an AEDAT 2.0 / 3.x file, overriding its header.

    Returns a :class:`Recording` whose ``chunks()`` streams the events in file order. Frame
    size from the file where it states one (AEDAT4, RAW header), else None. Raises InputError
    naming the file for a missing, empty, unknown or unreadable file."""
    path = Path(path)
    if fmt is not None and fmt not in FORMATS:
        raise InputError.option("--format", f"must be one of {', '.join(FORMATS)}, "
                                            f"not {fmt!r}")
    if topic is not None and fmt not in (None, "rosbag"):
        raise InputError.option("--topic", f"names a ROS bag topic; {fmt!r} has none")
    if path.is_dir():
        if fmt == "rosbag" or (fmt is None and is_rosbag(path)
                               and not (path / "events.txt").is_file()):
            return RosbagRecording(path, topic)
        if fmt not in (None, "rpg", "dissertation"):
            raise InputError(f"{path}: a folder is read as an RPG folder or a ROS 2 bag, "
                             f"not {fmt!r}")
        return RpgFolderRecording(path, fmt)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: file is empty")
    fmt = fmt or detect_format(path)
    if topic is not None and fmt != "rosbag":
        raise InputError.option("--topic", f"names a ROS bag topic; {path} is {fmt}")
    if sensor is not None and fmt not in ("aedat2", "aedat3"):
        raise InputError.option("--sensor", f"names the sensor of an AEDAT 2.0 / 3.x file; "
                                            f"{path} is {fmt}")
    if fmt == "rosbag":
        return RosbagRecording(path, topic)
    if fmt in ("aedat2", "aedat3"):
        if sensor is not None and str(sensor).upper() not in CHIP_SIZES:
            raise InputError.option("--sensor", f"must be one of {', '.join(CHIP_SIZES)}, "
                                                f"not {sensor!r}")
        rec = AedatLegacyRecording(path, sensor)
        if rec.format != fmt:
            raise InputError(f"{path}: is AEDAT {rec.version}, not {fmt}")
        return rec
    if fmt == "aedat4":
        return Aedat4Recording(path)
    if fmt in ("evt2", "evt3"):
        return RawRecording(path, fmt)
    if fmt in ("evt21", "dat", "es"):
        return FaeryRecording(path, fmt)
    if fmt == "hdf5":
        return Hdf5Recording(path)
    return TextRecording(path, fmt)


def read_imu(path: str | Path, fmt: str | None = None, time_offset_us: int = 0) -> Imu:
    """IMU samples from ``path``: a dissertation ``imu_data.csv`` (``t_us gx gy gz``), an RPG
    ``imu.txt`` (``t[s] ax ay az gx gy gz``), an RPG folder's imu.txt, or the IMU embedded in
    an AEDAT4 file (deg/s converted to rad/s). ``fmt``: "dissertation", "rpg" or "aedat4";
    None decides by content. Gyro in rad/s; timestamps in integer microseconds on the file's
    clock (not zeroed on the first sample, unlike the published code) plus ``time_offset_us``.
    """
    path = Path(path)
    if int(time_offset_us) != time_offset_us:
        raise InputError.option("time_offset_us", f"must be an integer, not {time_offset_us!r}")
    if fmt == "rosbag" or (fmt is None and is_rosbag(path)):
        imu = RosbagRecording(path).imu()
        if imu is None:
            raise InputError(f"{path}: ROS bag has no sensor_msgs/Imu topic")
        return _offset(imu, time_offset_us)
    if path.is_dir():
        path = path / "imu.txt"
    if not path.is_file():
        raise InputError(f"{path}: no such IMU file")
    if fmt is None:
        with open(path, "rb") as f:
            if f.read(len(AEDAT4_MAGIC)) == AEDAT4_MAGIC:
                fmt = "aedat4"
    if fmt == "aedat4":
        imu = Aedat4Recording(path).imu()
        if imu is None:
            raise InputError(f"{path}: AEDAT4 file has no IMU stream")
        return _offset(imu, time_offset_us)
    return read_imu_text(path, fmt, time_offset_us)


def _offset(imu: Imu, time_offset_us: int) -> Imu:
    if not time_offset_us:
        return imu
    return Imu(imu.t_us + int(time_offset_us), imu.gyro, imu.accel, imu.origin, imu.source)
