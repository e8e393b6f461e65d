"""HDF5 event files through ``h5py``: Prophesee's HDF5 event files and column layouts.

Two layouts are read (found by walking the file's datasets, the first match in name order):

* **Prophesee** (Metavision SDK's HDF5 event files): a group ``CD`` whose dataset ``events`` is
  a compound of fields ``x``, ``y``, ``p``, ``t`` (t in microseconds); the frame size from the
  root attribute ``geometry`` (``"1280x720"``) or ``width`` / ``height`` attributes. Metavision
  compresses ``events`` with its own ECF codec (HDF5 filter 0x8ECF = 36559), which HDF5 can read
  only with Prophesee's ``hdf5_ecf`` plugin on ``HDF5_PLUGIN_PATH``: without it the first read
  fails, and the error says so (naming the filter), with the alternative of exporting the file
  to RAW or DAT with Metavision.
* **Columns** (DSEC and other datasets written with h5py): a group (``events``, or the root)
  holding four 1-D datasets ``x``, ``y``, ``t``, ``p`` of one length; ``t`` in microseconds
  plus a scalar dataset or attribute ``t_offset`` where the file has one (DSEC stores times
  relative to it); ``p`` 0/1 (or -1/1, -1 -> 0); frame size from ``width`` / ``height``
  attributes of the group or the root, else None.

Events are read in slices of ``chunk_events`` in file order (never all at once); ``origin`` is
the event's index in its dataset (``file: DATASET event N``). A dataset that cannot be read, a
coordinate outside 0..65535 or a polarity other than 0, 1, -1 is an InputError naming the file,
the dataset and the first bad event, after the events before it were yielded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from evcollide.golden.types import EVENT_DTYPE
from evcollide.host.errors import InputError
from evcollide.host.readers.base import DEFAULT_CHUNK_EVENTS, EventChunk, Recording

__all__ = ["HDF5_MAGIC", "ECF_FILTER", "is_hdf5", "Hdf5Recording"]

HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
#: Prophesee's ECF codec, as an HDF5 filter id (0x8ECF).
ECF_FILTER = 0x8ECF
_COLUMNS = ("x", "y", "t", "p")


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


class Hdf5Recording(Recording):
    """An HDF5 event file in one of the layouts of the module docstring."""

    format = "hdf5"
    origin_kind = "event"

    def __init__(self, path: str | Path):
        super().__init__(path)
        import h5py
        try:
            f = h5py.File(self.path, "r")
        except OSError as e:
            raise InputError(f"{self.path}: cannot open as HDF5 ({_reason(e)})") from None
        with f:
            self.layout, self.dataset, size, self.t_offset_us, self.count = self._find(f)
        self.width, self.height = size if size is not None else (None, None)

    def _find(self, f):
        import h5py
        cd = f.get("CD")
        if isinstance(cd, h5py.Group) and isinstance(cd.get("events"), h5py.Dataset):
            ds = cd["events"]
            names = ds.dtype.names or ()
            if all(c in names for c in _COLUMNS):
                size = _size(f.attrs.get("geometry", "")) or self._wh(f.attrs)
                return "prophesee", ds.name, size, 0, int(ds.shape[0])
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
        listing = []
        f.visititems(lambda name, obj: listing.append(name)
                     if isinstance(obj, h5py.Dataset) else None)
        raise InputError(f"{self.path}: no HDF5 event layout (Prophesee CD/events, or datasets "
                         f"x, y, t, p of one length); datasets: "
                         f"{', '.join(listing[:12]) or 'none'}"
                         f"{' ...' if len(listing) > 12 else ''}")

    @staticmethod
    def _wh(attrs) -> tuple[int, int] | None:
        if "width" in attrs and "height" in attrs:
            return int(np.asarray(attrs["width"]).reshape(-1)[0]), \
                int(np.asarray(attrs["height"]).reshape(-1)[0])
        return None

    def where(self, origin: int) -> str:
        return f"{self.path}: {self.dataset} event {int(origin)}"

    def _read(self, f, start: int, stop: int) -> dict:
        try:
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
            raise InputError(f"{self.where(start)}: cannot read ({_reason(e)})") from None

    def _filters(self, f) -> set[int]:
        try:
            ds = f[self.dataset] if self.layout == "prophesee" else f[self.dataset]["t"]
            plist = ds.id.get_create_plist()
            return {plist.get_filter(i)[0] for i in range(plist.get_nfilters())}
        except Exception:                     # a file too broken to say
            return set()

    def chunks(self, chunk_events: int = DEFAULT_CHUNK_EVENTS) -> Iterator[EventChunk]:
        import h5py
        n = int(chunk_events)
        if n <= 0:
            raise ValueError(f"chunk_events must be positive, not {chunk_events!r}")
        with h5py.File(self.path, "r") as f:
            for start in range(0, self.count, n):
                stop = min(self.count, start + n)
                ev, bad = self._events(self._read(f, start, stop), start)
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
        p = np.asarray(cols["p"]).astype(np.int64)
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


def _reason(e: BaseException) -> str:
    text = " ".join(str(a) for a in e.args) if e.args else type(e).__name__
    return text.splitlines()[0] if text else type(e).__name__
