"""HDF5 event files (host/readers/hdf5.py): Prophesee's layout (uncompressed here) and the
DSEC-style columns, written with h5py and read back; the ECF message; errors."""

from __future__ import annotations

import numpy as np
import pytest

from evcollide.golden.types import EVENT_DTYPE
from evcollide.host.errors import InputError
from evcollide.host.readers import detect_format, open_recording
from evcollide.host.readers.hdf5 import ECF_FILTER, Hdf5Recording

h5py = pytest.importorskip("h5py")


def _events(n, seed=0, t0=0):
    rng = np.random.default_rng(seed)
    ev = np.zeros(n, EVENT_DTYPE)
    ev["t"] = t0 + np.sort(rng.integers(0, 1_000_000, n))
    ev["x"] = rng.integers(0, 640, n)
    ev["y"] = rng.integers(0, 480, n)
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
    assert str(e.value) == (f"{other}: no HDF5 event layout (Prophesee CD/events, or datasets "
                            f"x, y, t, p of one length); datasets: images")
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
