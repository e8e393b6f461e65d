"""HDF5 event files (host/readers/hdf5.py): Prophesee's layout (uncompressed here), MVSEC's
davis/{left,right} groups (events N x 4 float64, imu N x 6 + imu_ts) and the DSEC-style
columns, written with h5py and read back; the ECF message; errors."""

from __future__ import annotations

import numpy as np
import pytest

from evcollide.golden.types import EVENT_DTYPE
from evcollide.host.errors import InputError
from evcollide.host.readers import detect_format, open_recording
from evcollide.host.readers.hdf5 import ECF_FILTER, Hdf5Recording

h5py = pytest.importorskip("h5py")


def _events(n, seed=0, t0=0, span_us=1_000_000, size=(640, 480)):
    rng = np.random.default_rng(seed)
    ev = np.zeros(n, EVENT_DTYPE)
    ev["t"] = t0 + np.sort(rng.integers(0, span_us, n))
    ev["x"] = rng.integers(0, size[0], n)
    ev["y"] = rng.integers(0, size[1], n)
    ev["p"] = rng.integers(0, 2, n)
    return ev


def write_prophesee(path, ev, geometry="640x480"):
    dt = np.dtype([("x", "<u2"), ("y", "<u2"), ("p", "<i2"), ("t", "<i8")])
    a = np.zeros(len(ev), dt)
    for c in ("x", "y", "p", "t"):
        a[c] = ev[c]
    with h5py.File(path, "w") as f:
        f.attrs["geometry"] = geometry
        f.attrs["format"] = "ECF"
        g = f.create_group("CD")
        g.create_dataset("events", data=a, chunks=True)
        g.create_dataset("indexes", data=np.zeros(3, [("id", "<u8"), ("ts", "<i8")]))
    return path


def write_columns(path, ev, t_offset=None, group="events", attrs=None, p_signed=False):
    with h5py.File(path, "w") as f:
        g = f.create_group(group) if group != "/" else f
        off = 0 if t_offset is None else t_offset
        g.create_dataset("x", data=ev["x"].astype("<u2"))
        g.create_dataset("y", data=ev["y"].astype("<u2"))
        g.create_dataset("t", data=(ev["t"] - off).astype("<u4"))
        p = ev["p"].astype("<i1")
        g.create_dataset("p", data=np.where(p == 0, -1, 1).astype("<i1") if p_signed else p)
        if t_offset is not None:
            f.create_dataset("t_offset", data=np.int64(t_offset))
        for k, v in (attrs or {}).items():
            g.attrs[k] = v
        f.create_dataset("ms_to_idx", data=np.zeros(4, "<u8"))
    return path


def _all(rec, n=1 << 18):
    chunks = list(rec.chunks(n))
    return np.concatenate([c.events for c in chunks]), chunks


def test_prophesee_layout(tmp_path):
    ev = _events(3000)
    path = write_prophesee(tmp_path / "rec.hdf5", ev)
    assert detect_format(path) == "hdf5"
    rec = open_recording(path)
    assert (rec.layout, rec.dataset, rec.width, rec.height) == ("prophesee", "/CD/events", 640,
                                                                 480)
    got, chunks = _all(rec, 700)
    assert np.array_equal(got, ev)
    assert [len(c.events) for c in chunks] == [700] * 4 + [200]
    assert np.array_equal(np.concatenate([c.origin for c in chunks]), np.arange(3000))
    assert rec.where(5) == f"{path}: /CD/events event 5"


def test_columns_layout_with_offset_and_signed_polarity(tmp_path):
    ev = _events(2000, seed=1, t0=1_600_000_000_000_000)
    path = write_columns(tmp_path / "events.h5", ev, t_offset=int(ev["t"][0]),
                         attrs={"width": 640, "height": 480}, p_signed=True)
    rec = open_recording(path)
    assert (rec.layout, rec.dataset, rec.t_offset_us, rec.width) == ("columns", "/events",
                                                                     int(ev["t"][0]), 640)
    assert np.array_equal(_all(rec, 333)[0], ev)
    small = _events(10, seed=3)
    root = write_columns(tmp_path / "root.h5", small, group="/")
    r = open_recording(root)
    assert (r.dataset, r.width) == ("/", None) and np.array_equal(_all(r)[0], small)


def test_errors(tmp_path):
    ev = _events(100, seed=2)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.create_dataset("images", data=np.zeros((2, 3)))
    with pytest.raises(InputError) as e:
        open_recording(other)
    assert str(e.value) == (f"{other}: no HDF5 event layout (Prophesee CD/events, MVSEC "
                            f"davis/left/events, or datasets x, y, t, p of one length); "
                            f"datasets: images")
    bad = ev.copy()
    path = write_columns(tmp_path / "badp.h5", bad)
    with h5py.File(path, "r+") as f:
        p = f["events/p"][()]
        p[57] = 3
        del f["events/p"]
        f["events"].create_dataset("p", data=p)
    got = []
    with pytest.raises(InputError) as e:
        for c in open_recording(path).chunks(50):
            got.append(c.events)
    assert str(e.value) == f"{path}: /events event 57: polarity must be 0, 1 or -1, got 3"
    assert np.array_equal(np.concatenate(got), ev[:57])
    fl = tmp_path / "float.h5"
    with h5py.File(fl, "w") as f:
        for c in ("x", "y", "p"):
            f.create_dataset(c, data=ev[c])
        f.create_dataset("t", data=ev["t"] * 1e-6)
    with pytest.raises(InputError) as e:
        list(open_recording(fl).chunks())
    assert str(e.value) == (f"{fl}: / event 0: timestamps are float64 (seconds?): integer "
                            f"microseconds are read")
    broken = tmp_path / "broken.hdf5"
    broken.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(64))
    with pytest.raises(InputError) as e:
        open_recording(broken)
    assert str(e.value).startswith(f"{broken}: cannot open as HDF5 (")


def test_ecf_compressed_names_the_plugin(tmp_path, monkeypatch):
    # Prophesee's files compress CD/events with the ECF filter; without its plugin HDF5 fails
    # to read the data: the message names the filter and the way out
    path = write_prophesee(tmp_path / "ecf.hdf5", _events(10))
    rec = open_recording(path)

    def fail(self, key):
        raise OSError("Can't read data (can't open directory: /usr/local/hdf5/lib/plugin)")

    monkeypatch.setattr(h5py.Dataset, "__getitem__", fail)
    monkeypatch.setattr(Hdf5Recording, "_filters", lambda self, f: {ECF_FILTER})
    with pytest.raises(InputError) as e:
        list(rec.chunks())
    assert str(e.value) == (f"{path}: /CD/events event 0: compressed with Prophesee's ECF codec "
                            f"(HDF5 filter 0x8ECF), which needs Prophesee's hdf5_ecf plugin on "
                            f"HDF5_PLUGIN_PATH; or export the file to RAW or DAT with Metavision")


# --- MVSEC ------------------------------------------------------------------------------------
# A *_data.hdf5 file of MVSEC holds, per DAVIS, davis/<side>/events (N x 4 float64 rows x, y,
# t [s, ROS time], p -1/+1), imu (N x 6: ax ay az [m/s^2], gx gy gz [rad/s]) and imu_ts [s],
# image_raw (N x 260 x 346 uint8) and image_raw_ts; written here with h5py the same way.

T0_US = 1_506_117_000_000_000          # a ROS time of 2017, in microseconds


def _davis_events(n, seed=0, t0=T0_US):
    return _events(n, seed, t0, 20_000_000, (346, 260))


def _rows(ev):
    """MVSEC's rows: x, y, t in float64 seconds, p as -1/+1."""
    return np.stack([ev["x"].astype(np.float64), ev["y"].astype(np.float64),
                     ev["t"] / 1e6, np.where(ev["p"] == 1, 1.0, -1.0)], axis=1)


def _imu_rows(n, seed=0):
    rng = np.random.default_rng(seed)
    t_us = T0_US + np.arange(n, dtype=np.int64) * 1000 + 37
    data = np.concatenate([rng.normal(0, 9.8, (n, 3)), rng.normal(0, 2.0, (n, 3))], axis=1)
    return t_us, data


def write_mvsec(path, sides=None, images=False, attrs=None):
    """``sides``: {"left": (events, (imu_t_us, imu_rows) or None), ...}."""
    with h5py.File(path, "w") as f:
        davis = f.create_group("davis")
        for side, (ev, imu) in sides.items():
            g = davis.create_group(side)
            g.create_dataset("events", data=ev if ev.dtype == np.float64 else _rows(ev),
                             chunks=True)
            if imu is not None:
                t_us, rows = imu
                g.create_dataset("imu", data=rows)
                g.create_dataset("imu_ts", data=t_us / 1e6)
            if images:
                shape = images if isinstance(images, tuple) else (260, 346)
                g.create_dataset("image_raw", data=np.zeros((3,) + shape, np.uint8))
                g.create_dataset("image_raw_ts", data=T0_US / 1e6 + np.arange(3) * 0.03)
            for k, v in (attrs or {}).items():
                g.attrs[k] = v
        f.create_group("velodyne").create_dataset("scans", data=np.zeros((2, 5, 4),
                                                                          np.float32))
    return path


def test_mvsec_layout(tmp_path, monkeypatch):
    left, right = _davis_events(2500, seed=4), _davis_events(900, seed=5)
    imu_l, imu_r = _imu_rows(40, seed=6), _imu_rows(30, seed=7)
    path = write_mvsec(tmp_path / "indoor_flying1_data.hdf5",
                       {"left": (left, imu_l), "right": (right, imu_r)}, images=True)
    assert detect_format(path) == "hdf5"
    rec = open_recording(path)
    assert isinstance(rec, Hdf5Recording)
    assert (rec.layout, rec.dataset, rec.group, rec.width, rec.height) == (
        "mvsec", "/davis/left/events", "/davis/left", 346, 260)
    cam = rec.camera()
    assert (cam.width, cam.height, cam.has_intrinsics) == (346, 260, False)
    # read in slices of chunk_events, never whole
    reads = []
    getitem = h5py.Dataset.__getitem__

    def spy(self, key):
        if self.name == "/davis/left/events":
            reads.append(key)
        return getitem(self, key)

    monkeypatch.setattr(h5py.Dataset, "__getitem__", spy)
    got, chunks = _all(rec, 700)
    monkeypatch.undo()
    assert reads == [slice(0, 700), slice(700, 1400), slice(1400, 2100), slice(2100, 2500)]
    assert np.array_equal(got, left)              # t exact microseconds on the ROS clock
    assert got["t"][0] > T0_US
    assert [len(c.events) for c in chunks] == [700, 700, 700, 400]
    assert np.array_equal(np.concatenate([c.origin for c in chunks]), np.arange(2500))
    assert rec.where(5) == f"{path}: /davis/left/events event 5"
    imu = rec.imu()
    assert np.array_equal(imu.t_us, imu_l[0])
    assert np.array_equal(imu.gyro, imu_l[1][:, 3:6])     # rad/s, as stored
    assert np.allclose(imu.accel, imu_l[1][:, 0:3] / 9.80665, rtol=1e-15, atol=0)
    assert imu.source == f"{path}: /davis/left/imu" and imu.origin is None
    r = Hdf5Recording(path, group="right")
    assert (r.dataset, r.group, r.width) == ("/davis/right/events", "/davis/right", 346)
    assert np.array_equal(_all(r, 256)[0], right)
    assert np.array_equal(r.imu().t_us, imu_r[0])
    assert np.array_equal(r.imu().gyro, imu_r[1][:, 3:6])
    assert Hdf5Recording(path, group="/davis/right").dataset == "/davis/right/events"


def test_mvsec_time_rounding_and_polarity(tmp_path):
    rows = np.array([[0, 0, 1506117000.000001, 1.0],
                     [345, 259, 1506117000.000002, -1.0],
                     [3, 4, 1.0000004, 1.0],             # 1000000.4 us -> 1000000
                     [5, 6, 1.0000006, -1.0],            # 1000000.6 us -> 1000001
                     [7, 8, 2.0, 0.0],                   # 0/1 polarity accepted: 0 -> 0
                     [9, 10, 2.000001, 1.0]])
    path = write_mvsec(tmp_path / "r.hdf5", {"left": (rows, None)})
    rec = open_recording(path)
    got = _all(rec, 4)[0]
    assert got["t"].tolist() == [1506117000000001, 1506117000000002, 1000000, 1000001,
                                 2000000, 2000001]
    assert got["x"].tolist() == [0, 345, 3, 5, 7, 9]
    assert got["y"].tolist() == [0, 259, 4, 6, 8, 10]
    assert got["p"].tolist() == [1, 0, 1, 0, 0, 1]
    assert rec.imu() is None                              # no imu / imu_ts in the group


def test_mvsec_right_only(tmp_path):
    ev, imu = _davis_events(300, seed=8), _imu_rows(12, seed=9)
    path = write_mvsec(tmp_path / "right_data.hdf5", {"right": (ev, imu)})
    rec = open_recording(path)
    assert (rec.layout, rec.dataset, rec.group) == ("mvsec", "/davis/right/events",
                                                     "/davis/right")
    assert np.array_equal(_all(rec, 128)[0], ev)
    assert np.array_equal(rec.imu().t_us, imu[0])
    assert np.array_equal(rec.imu().gyro, imu[1][:, 3:6])
    with pytest.raises(InputError) as e:
        Hdf5Recording(path, group="left")
    assert str(e.value) == (f"{path}: no MVSEC events /davis/left/events (group 'left'); "
                            f"MVSEC events in the file: /davis/right/events")


def test_mvsec_frame_size_from_the_file(tmp_path):
    ev = _davis_events(10, seed=10)
    a = write_mvsec(tmp_path / "a.hdf5", {"left": (ev, None)}, attrs={"width": 640,
                                                                      "height": 480})
    assert (open_recording(a).width, open_recording(a).height) == (640, 480)
    b = write_mvsec(tmp_path / "b.hdf5", {"left": (ev, None)}, images=(300, 400))
    assert (open_recording(b).width, open_recording(b).height) == (400, 300)
    c = write_mvsec(tmp_path / "c.hdf5", {"left": (ev, None)}, images=True)
    assert (open_recording(c).camera().width, open_recording(c).camera().height) == (346, 260)


def _bad_rows(tmp_path, name, i, col, value, n=200):
    """A file whose event ``i`` has ``value`` in column ``col``: (path, message); the events
    before it were yielded, exactly."""
    ev = _davis_events(n, seed=11)
    rows = _rows(ev)
    rows[i, col] = value
    path = write_mvsec(tmp_path / name, {"left": (rows, None)})
    got = []
    with pytest.raises(InputError) as e:
        for c in open_recording(path).chunks(50):
            got.append(c.events)
    good = np.concatenate(got) if got else np.zeros(0, EVENT_DTYPE)
    assert np.array_equal(good, ev[:i])
    return path, str(e.value)


def test_mvsec_bad_events(tmp_path):
    path, msg = _bad_rows(tmp_path, "p.hdf5", 57, 3, 0.5)
    assert msg == f"{path}: /davis/left/events event 57: polarity must be -1 or 1 (or 0 / 1), " \
                  f"got 0.5"
    path, msg = _bad_rows(tmp_path, "x.hdf5", 123, 0, 12.5)
    assert msg == f"{path}: /davis/left/events event 123: coordinate x=12.5 is not an integer " \
                  f"in 0..345"
    path, msg = _bad_rows(tmp_path, "y.hdf5", 0, 1, 260.0)
    assert msg == f"{path}: /davis/left/events event 0: coordinate y=260.0 is not an integer " \
                  f"in 0..259"
    path, msg = _bad_rows(tmp_path, "t.hdf5", 150, 2, np.nan)
    assert msg == f"{path}: /davis/left/events event 150: non-finite time nan"


def test_mvsec_refusals(tmp_path):
    # an N x 4 float array elsewhere is not taken for MVSEC events
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.create_group("cam0").create_dataset("events", data=_rows(_davis_events(5)))
    with pytest.raises(InputError) as e:
        open_recording(other)
    assert str(e.value) == (f"{other}: /cam0/events is an N x 4 float64 array outside "
                            f"davis/left and davis/right: N x 4 events (x, y, t [s], p) are "
                            f"read only as MVSEC's davis/left/events or davis/right/events")
    # davis/left/events of another shape
    odd = tmp_path / "odd.hdf5"
    with h5py.File(odd, "w") as f:
        f.create_dataset("davis/left/events", data=np.zeros((5, 3)))
    with pytest.raises(InputError) as e:
        open_recording(odd)
    assert str(e.value) == (f"{odd}: /davis/left/events is a float64 array of shape (5, 3), "
                            f"not MVSEC's N x 4 floats (x, y, t [s], p)")
    # an imu that is not N x 6 with N imu_ts
    path = write_mvsec(tmp_path / "imu.hdf5", {"left": (_davis_events(5), _imu_rows(4))})
    with h5py.File(path, "r+") as f:
        del f["davis/left/imu_ts"]
        f["davis/left"].create_dataset("imu_ts", data=np.zeros(3))
    with pytest.raises(InputError) as e:
        open_recording(path).imu()
    assert str(e.value) == (f"{path}: /davis/left/imu and /davis/left/imu_ts are a float64 "
                            f"array of shape (4, 6) and a float64 array of shape (3,), not "
                            f"MVSEC's N x 6 (ax ay az gx gy gz) and N float seconds")
