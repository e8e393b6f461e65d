"""HDF5 event files through ``h5py``: Prophesee's HDF5 event files, MVSEC and column layouts.

Three layouts are read (tried in this order; column groups in name order):

* **Prophesee** (Metavision SDK's HDF5 event files): a group ``CD`` whose dataset ``events`` is
  a compound of fields ``x``, ``y``, ``p``, ``t`` (t in microseconds); the frame size from the
  root attribute ``geometry`` (``"1280x720"``) or ``width`` / ``height`` attributes. Metavision
  compresses ``events`` with its own ECF codec (HDF5 filter 0x8ECF = 36559), which HDF5 can read
  only with Prophesee's ``hdf5_ecf`` plugin on ``HDF5_PLUGIN_PATH``: without it the first read
  fails, and the error says so (naming the filter), with the alternative of exporting the file
  to RAW or DAT with Metavision.
* **MVSEC** (the Multi Vehicle Stereo Event Camera dataset, Zhu et al. 2018: two DAVIS 346
  on a handheld rig, a hexacopter, a car and a motorcycle; its ``*_data.hdf5`` files): groups
  ``davis/left`` and ``davis/right``, each with ``events``, an N x 4 float64 array of rows
  ``x, y, t, p``: ``t`` the ROS time in seconds (``ts.to_sec()`` of the bag's
  ``dvs_msgs/Event``), ``p`` -1 / +1 (the bag's bool polarity mapped to -1 / +1). ``t`` is read
  as ``round(t * 1e6)``, integer microseconds on the ROS clock, not shifted (as the rosbag
  reader keeps the bag's clock and the column layout adds DSEC's ``t_offset``); the DAVIS
  driver stamps whole microseconds, so rounding recovers them from the float64 seconds.
  ``p`` +1 -> 1, -1 -> 0 (0 / 1 is accepted too). x and y must be integers inside the frame.
  The left DAVIS is read, or the right one when the file has only ``davis/right/events``;
  ``group="right"`` (or ``"davis/right"``) chooses. Frame size: ``width`` / ``height``
  attributes of the group, ``davis`` or the root where present, else the shape (N, H, W) of the
  group's ``image_raw`` frames, else the DAVIS 346's 346 x 260.
  **IMU** (``imu()``): the group's ``imu``, N x 6 float64 rows ``ax ay az gx gy gz``
  (``linear_acceleration`` then ``angular_velocity`` of the bag's ``sensor_msgs/Imu``: m/s^2
  and rad/s, the DAVIS driver converting the sensor's g and deg/s), and ``imu_ts``, N float64
  seconds (``header.stamp``, the clock of the events): gyro kept in rad/s in the IMU's own
  frame, accel converted to g (the unit of the AEDAT4 and rosbag readers), times
  ``round(imu_ts * 1e6)`` microseconds. The camera-to-IMU rotation (``T_cam_imu``) is in
  MVSEC's calibration yaml files, not in the HDF5 file; intrinsics likewise.
  Sources: the dataset's converter ``tools/mvsec_simple_reader/mvsec_h5py.py`` and
  ``mvsec_reader.py`` (EventReader.event_msg_to_numpy, IMUReader.msg_to_numpy) in
  github.com/daniilidis-group/mvsec, its website's data format page, and the DAVIS driver of
  ``rpg_dvs_ros`` (accel g * 9.81, gyro deg/s * pi / 180, IMU stamped like the events).
  An N x 4 floating-point array anywhere else is refused with a one-line message (it is read
  only where MVSEC puts it), as is a ``davis/*/events`` dataset of another shape or type.
* **Columns** (DSEC and other datasets written with h5py): a group (``events``, or the root)
  holding four 1-D datasets ``x``, ``y``, ``t``, ``p`` of one length; ``t`` in microseconds
  plus a scalar dataset or attribute ``t_offset`` where the file has one (DSEC stores times
  relative to it); ``p`` 0/1 (or -1/1, -1 -> 0); frame size from ``width`` / ``height``
  attributes of the group or the root, else None.

Events are read in slices of ``chunk_events`` in file order (never all at once); ``origin`` is
the event's index in its dataset (``file: DATASET event N``). A dataset that cannot be read, a
coordinate that is not an integer in range (0..65535; MVSEC: inside the frame), a polarity
other than 0, 1, -1 or an MVSEC time that is not finite is an InputError naming the file, the
dataset and the first bad event, after the events before it were yielded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from evcollide.golden.types import EVENT_DTYPE, Imu
from evcollide.host.errors import InputError
from evcollide.host.readers.base import (DEFAULT_CHUNK_EVENTS, STANDARD_GRAVITY, EventChunk,
                                         Recording, first_bad, reason)

__all__ = ["HDF5_MAGIC", "ECF_FILTER", "DAVIS346_SIZE", "is_hdf5", "Hdf5Recording"]

HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
#: Prophesee's ECF codec, as an HDF5 filter id (0x8ECF).
ECF_FILTER = 0x8ECF
#: The frame of MVSEC's DAVIS 346 cameras (width, height).
DAVIS346_SIZE = (346, 260)
_COLUMNS = ("x", "y", "t", "p")
_INT64_US = float(2 ** 63)


def is_hdf5(path: str | Path) -> bool:
    """The HDF5 signature at byte 0 (or after a user block of 512, 1024 or 2048 bytes)."""
    try:
        with open(path, "rb") as f:
            for off in (0, 512, 1024, 2048):
                f.seek(off)
                if f.read(8) == HDF5_MAGIC:
                    return True
    except OSError:
        return False
    return False


def _size(text) -> tuple[int, int] | None:
    if isinstance(text, bytes):
        text = text.decode("latin-1")
    parts = str(text).lower().replace(" ", "").split("x")
    if len(parts) == 2 and all(p.isdigit() for p in parts):
        return int(parts[0]), int(parts[1])
    return None


def _is_nx4_float(obj) -> bool:
    import h5py
    return (isinstance(obj, h5py.Dataset) and len(obj.shape) == 2 and obj.shape[1] == 4
            and obj.dtype.fields is None and np.issubdtype(obj.dtype, np.floating))


def _describe(obj) -> str:
    import h5py
    if not isinstance(obj, h5py.Dataset):
        return "a group"
    return f"a {obj.dtype} array of shape {tuple(obj.shape)}"


class Hdf5Recording(Recording):
    """An HDF5 event file in one of the layouts of the module docstring. ``group``: the DAVIS
    of an MVSEC file, ``"left"`` or ``"right"`` (or ``"davis/left"``, ``"/davis/right"``);
    None reads the left one, or the right one when only it has events."""

    format = "hdf5"
    origin_kind = "event"

    def __init__(self, path: str | Path, group: str | None = None):
        super().__init__(path)
        import h5py
        self.group: str | None = None
        self._imu: Imu | None = None
        try:
            f = h5py.File(self.path, "r")
        except OSError as e:
            raise InputError(f"{self.path}: cannot open as HDF5 ({reason(e)})") from None
        with f:
            self.layout, self.dataset, size, self.t_offset_us, self.count = self._find(f, group)
        self.width, self.height = size if size is not None else (None, None)

    def _find(self, f, group=None):
        import h5py
        cd = f.get("CD")
        if group is None and isinstance(cd, h5py.Group) \
                and isinstance(cd.get("events"), h5py.Dataset):
            ds = cd["events"]
            names = ds.dtype.names or ()
            if all(c in names for c in _COLUMNS):
                size = _size(f.attrs.get("geometry", "")) or self._wh(f.attrs)
                return "prophesee", ds.name, size, 0, int(ds.shape[0])
        mvsec = self._mvsec(f, group)
        if mvsec is not None:
            return mvsec
        found = []
        f.visititems(lambda name, obj: found.append(name) if isinstance(obj, h5py.Group)
                     and all(isinstance(obj.get(c), h5py.Dataset) for c in _COLUMNS) else None)
        groups = (["/"] if all(isinstance(f.get(c), h5py.Dataset) for c in _COLUMNS) else []) \
            + sorted(found)
        for g in groups:
            grp = f[g]
            lengths = {grp[c].shape for c in _COLUMNS}
            if len(lengths) != 1 or len(next(iter(lengths))) != 1:
                continue
            off = 0
            for holder in (grp, f):
                if "t_offset" in holder.attrs:
                    off = int(np.asarray(holder.attrs["t_offset"]).reshape(-1)[0])
                    break
                if isinstance(holder.get("t_offset"), h5py.Dataset):
                    off = int(np.asarray(holder["t_offset"][()]).reshape(-1)[0])
                    break
            size = self._wh(grp.attrs) or self._wh(f.attrs)
            return "columns", grp.name, size, off, int(grp["t"].shape[0])
        listing, nx4 = [], []

        def datasets(name, obj):
            if isinstance(obj, h5py.Dataset):
                listing.append(name)
                if _is_nx4_float(obj):
                    nx4.append(obj)

        f.visititems(datasets)
        if nx4:
            d = nx4[0]
            raise InputError(f"{self.path}: {d.name} is an N x 4 {d.dtype} array outside "
                             f"davis/left and davis/right: N x 4 events (x, y, t [s], p) are "
                             f"read only as MVSEC's davis/left/events or davis/right/events")
        raise InputError(f"{self.path}: no HDF5 event layout (Prophesee CD/events, MVSEC "
                         f"davis/left/events, or datasets x, y, t, p of one length); datasets: "
                         f"{', '.join(listing[:12]) or 'none'}"
                         f"{' ...' if len(listing) > 12 else ''}")

    def _mvsec(self, f, group):
        """The MVSEC layout's ``_find`` tuple, or None when the file has no ``davis/*/events``
        dataset (with ``group`` given: an InputError instead)."""
        import h5py
        if group is None:
            for side in ("davis/left", "davis/right"):
                g = f.get(side)
                if isinstance(g, h5py.Group) and isinstance(g.get("events"), h5py.Dataset):
                    break
            else:
                return None
        else:
            side = str(group).strip("/")
            side = side if "/" in side else f"davis/{side}"
            g = f.get(side)
            if not isinstance(g, h5py.Group) or "events" not in g:
                have = [n for n in ("davis/left", "davis/right")
                        if isinstance(f.get(n), h5py.Group) and "events" in f[n]]
                raise InputError(f"{self.path}: no MVSEC events /{side}/events (group "
                                 f"{group!r}); MVSEC events in the file: "
                                 f"{', '.join('/' + n + '/events' for n in have) or 'none'}")
        ds = g["events"]
        if not _is_nx4_float(ds):
            raise InputError(f"{self.path}: /{side}/events is {_describe(ds)}, not MVSEC's "
                             f"N x 4 floats (x, y, t [s], p)")
        self.group = g.name
        size = self._wh(g.attrs) or self._wh(g.parent.attrs) or self._wh(f.attrs)
        img = g.get("image_raw")
        if size is None and isinstance(img, h5py.Dataset) and len(img.shape) == 3 \
                and img.shape[1] > 0 and img.shape[2] > 0:
            size = int(img.shape[2]), int(img.shape[1])
        return "mvsec", ds.name, size or DAVIS346_SIZE, 0, int(ds.shape[0])

    @staticmethod
    def _wh(attrs) -> tuple[int, int] | None:
        if "width" in attrs and "height" in attrs:
            return int(np.asarray(attrs["width"]).reshape(-1)[0]), \
                int(np.asarray(attrs["height"]).reshape(-1)[0])
        return None

    def where(self, origin: int) -> str:
        return f"{self.path}: {self.dataset} event {int(origin)}"

    def _read(self, f, start: int, stop: int):
        try:
            if self.layout == "mvsec":
                return np.asarray(f[self.dataset][start:stop], dtype=np.float64)
            if self.layout == "prophesee":
                a = f[self.dataset][start:stop]
                return {c: a[c] for c in _COLUMNS}
            g = f[self.dataset]
            return {c: g[c][start:stop] for c in _COLUMNS}
        except (OSError, ValueError) as e:
            filters = self._filters(f)
            if ECF_FILTER in filters:
                raise InputError(
                    f"{self.where(start)}: compressed with Prophesee's ECF codec (HDF5 filter "
                    f"0x8ECF), which needs Prophesee's hdf5_ecf plugin on HDF5_PLUGIN_PATH; or "
                    f"export the file to RAW or DAT with Metavision") from None
            raise InputError(f"{self.where(start)}: cannot read ({reason(e)})") from None

    def _filters(self, f) -> set[int]:
        try:
            ds = f[self.dataset]["t"] if self.layout == "columns" else f[self.dataset]
            plist = ds.id.get_create_plist()
            return {plist.get_filter(i)[0] for i in range(plist.get_nfilters())}
        except Exception:                     # a file too broken to say
            return set()

    def chunks(self, chunk_events: int = DEFAULT_CHUNK_EVENTS) -> Iterator[EventChunk]:
        import h5py
        n = int(chunk_events)
        if n <= 0:
            raise ValueError(f"chunk_events must be positive, not {chunk_events!r}")
        convert = self._mvsec_events if self.layout == "mvsec" else self._events
        with h5py.File(self.path, "r") as f:
            for start in range(0, self.count, n):
                stop = min(self.count, start + n)
                ev, bad = convert(self._read(f, start, stop), start)
                origin = np.arange(start, stop, dtype=np.int64)
                if bad is not None:
                    i, message = bad
                    if i:
                        yield EventChunk(ev[:i], origin[:i])
                    raise InputError(f"{self.where(start + i)}: {message}")
                yield EventChunk(ev, origin)

    def _events(self, cols: dict, start: int):
        """``(events, bad)``: the slice's events, and ``(index, message)`` of its first bad
        event or None."""
        x = np.asarray(cols["x"])
        y = np.asarray(cols["y"])
        t = np.asarray(cols["t"])
        if not np.issubdtype(t.dtype, np.integer):
            return None, (0, f"timestamps are {t.dtype} (seconds?): integer microseconds are "
                             f"read")
        p = np.asarray(cols["p"])
        bads = []
        for name, v in (("x", x), ("y", y)):
            b = np.flatnonzero((v < 0) | (v > 65535) | (v != np.floor(v)))
            if b.shape[0]:
                bads.append((int(b[0]), f"coordinate {name}={v[b[0]]} is not an integer in "
                                        f"0..65535"))
        b = np.flatnonzero((p != 0) & (p != 1) & (p != -1))
        if b.shape[0]:
            bads.append((int(b[0]), f"polarity must be 0, 1 or -1, got {p[b[0]]}"))
        ok = min((i for i, _ in bads), default=x.shape[0])
        ev = np.empty(ok, dtype=EVENT_DTYPE)
        ev["t"] = t[:ok].astype(np.int64) + int(self.t_offset_us)
        ev["x"] = x[:ok]
        ev["y"] = y[:ok]
        ev["p"] = p[:ok] == 1
        return ev, (min(bads) if bads else None)

    def _mvsec_events(self, rows: np.ndarray, start: int):
        """``(events, bad)`` of an MVSEC slice (rows ``x, y, t [s], p``), as :meth:`_events`."""
        x, y, t, p = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3]
        us = t * 1e6
        checks = [
            (~((x >= 0) & (x < self.width) & (x == np.floor(x))),
             lambda i: f"coordinate x={float(x[i])!r} is not an integer in 0..{self.width - 1}"),
            (~((y >= 0) & (y < self.height) & (y == np.floor(y))),
             lambda i: f"coordinate y={float(y[i])!r} is not an integer in 0..{self.height - 1}"),
            (~np.isfinite(us), lambda i: f"non-finite time {float(t[i])!r}"),
            (np.abs(us) >= _INT64_US,
             lambda i: f"time {float(t[i])!r} s out of range (int64 microseconds)"),
            ((p != 1) & (p != -1) & (p != 0),
             lambda i: f"polarity must be -1 or 1 (or 0 / 1), got {float(p[i])!r}"),
        ]
        bad = first_bad(*checks)
        ok = rows.shape[0] if bad is None else bad[0]
        ev = np.empty(ok, dtype=EVENT_DTYPE)
        ev["t"] = np.rint(us[:ok]).astype(np.int64)
        ev["x"] = x[:ok]
        ev["y"] = y[:ok]
        ev["p"] = p[:ok] == 1
        return ev, bad

    def imu(self) -> Imu | None:
        """MVSEC: the group's ``imu`` and ``imu_ts`` (module docstring): gyro rad/s in the
        IMU's frame, accel in g, ``t_us`` on the events' clock; ``source`` names the file and
        dataset, ``origin`` None. None for the other layouts and an MVSEC group without
        ``imu``; an InputError for an ``imu`` that is not N x 6 with N ``imu_ts`` or holds a
        non-finite value."""
        if self.layout != "mvsec":
            return None
        if self._imu is None:
            import h5py
            with h5py.File(self.path, "r") as f:
                g = f[self.group]
                data, ts = g.get("imu"), g.get("imu_ts")
                if data is None and ts is None:
                    return None
                name = f"{self.group}/imu"
                if not (isinstance(data, h5py.Dataset) and isinstance(ts, h5py.Dataset)
                        and len(data.shape) == 2 and data.shape[1] == 6
                        and tuple(ts.shape) == (data.shape[0],)
                        and np.issubdtype(data.dtype, np.number)
                        and np.issubdtype(ts.dtype, np.floating)):
                    raise InputError(f"{self.path}: {name} and {name}_ts are "
                                     f"{_describe(data) if data is not None else 'missing'} and "
                                     f"{_describe(ts) if ts is not None else 'missing'}, not "
                                     f"MVSEC's N x 6 (ax ay az gx gy gz) and N float seconds")
                a = np.asarray(data[()], dtype=np.float64)
                s = np.asarray(ts[()], dtype=np.float64)
            us = s * 1e6
            bad = np.flatnonzero(~np.isfinite(us) | (np.abs(us) >= _INT64_US)
                                 | ~np.all(np.isfinite(a), axis=1))
            if bad.shape[0]:
                i = int(bad[0])
                raise InputError(f"{self.path}: {name} sample {i}: non-finite value or time "
                                 f"out of range (t={float(s[i])!r} s)")
            self._imu = Imu(np.rint(us).astype(np.int64), a[:, 3:6].copy(),
                            a[:, 0:3] / STANDARD_GRAVITY, None, f"{self.path}: {name}")
        return self._imu

