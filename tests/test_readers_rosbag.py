"""ROS bag reader (host/readers/rosbag.py): ROS 1 and ROS 2 bags written here with rosbags'
own writers, read back: events, frame size, IMU, CameraInfo, topic choice, errors; and
``event_camera_msgs/EventPacket`` bags (EVT 3.0 split across packets anywhere, "mono", the
ROS-time mapping, libcaer_driver's "libcaer_cmp" and "libcaer" on the sensor clock, refused
encodings, cut and malformed payloads)."""

from __future__ import annotations

import numpy as np
import pytest

from evcollide.host.errors import InputError
from evcollide.host.readers import detect_format, open_recording, read_imu
from evcollide.host.readers.rosbag import RosbagRecording, is_rosbag

rosbags = pytest.importorskip("rosbags")

from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

EVENT = "uint16 x\nuint16 y\ntime ts\nbool polarity\n"
EVENT2 = "uint16 x\nuint16 y\nbuiltin_interfaces/Time ts\nbool polarity\n"
ARRAY = "std_msgs/Header header\nuint32 height\nuint32 width\n{pkg}/Event[] events\n"
T0 = 1_500_000_000  # seconds: a ROS clock value of 2017


def _store(ros2: bool, pkg: str = "dvs_msgs"):
    store = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    add = get_types_from_msg(EVENT2 if ros2 else EVENT, f"{pkg}/msg/Event")
    add.update(get_types_from_msg(ARRAY.format(pkg=pkg), f"{pkg}/msg/EventArray"))
    store.register(add)
    return store


def _events(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    from evcollide.golden.types import EVENT_DTYPE
    ev = np.zeros(n, dtype=EVENT_DTYPE)
    ev["t"] = T0 * 1_000_000 + np.sort(rng.integers(0, 2_000_000, n))
    ev["x"] = rng.integers(0, 240, n)
    ev["y"] = rng.integers(0, 180, n)
    ev["p"] = rng.integers(0, 2, n)
    return ev


def write_bag(path, ev, *, ros2=False, per_msg=1000, pkg="dvs_msgs", topic="/dvs/events",
              size=(240, 180), imu=None, camera=True, extra_topics=()):
    """A bag of ``ev`` split into messages of ``per_msg`` events, with ``imu`` ((t_us, gyro)
    rows) on /dvs/imu and one CameraInfo on /dvs/camera_info."""
    store = _store(ros2, pkg)
    T = store.types
    Time = T["builtin_interfaces/msg/Time"]
    Header = T["std_msgs/msg/Header"]
    Ev, Arr = T[f"{pkg}/msg/Event"], T[f"{pkg}/msg/EventArray"]

    def stamp(us):
        return Time(sec=int(us) // 1_000_000, nanosec=int(us) % 1_000_000 * 1000)

    def hdr(us, seq=0):
        return Header(stamp=stamp(us), frame_id="cam") if ros2 else \
            Header(seq=seq, stamp=stamp(us), frame_id="cam")

    ser = store.serialize_cdr if ros2 else store.serialize_ros1
    msgs = []
    for k in range(0, len(ev), per_msg):
        part = ev[k:k + per_msg]
        es = [Ev(x=int(e["x"]), y=int(e["y"]), ts=stamp(e["t"]), polarity=bool(e["p"]))
              for e in part]
        m = Arr(header=hdr(part["t"][0], k), height=size[1], width=size[0], events=es)
        msgs.append((topic, Arr.__msgtype__, int(part["t"][-1]) * 1000, m))
    if imu is not None:
        Imu, V3, Q = (T["sensor_msgs/msg/Imu"], T["geometry_msgs/msg/Vector3"],
                      T["geometry_msgs/msg/Quaternion"])
        z9 = np.zeros(9)
        for i, (t, g) in enumerate(imu):
            m = Imu(header=hdr(t, i), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=z9, angular_velocity=V3(x=g[0], y=g[1], z=g[2]),
                    angular_velocity_covariance=z9,
                    linear_acceleration=V3(x=0.0, y=0.0, z=9.80665),
                    linear_acceleration_covariance=z9)
            msgs.append(("/dvs/imu", Imu.__msgtype__, int(t) * 1000, m))
    if camera:
        CI = T["sensor_msgs/msg/CameraInfo"]
        ROI = T["sensor_msgs/msg/RegionOfInterest"]
        k = np.array([199.1, 0, 132.2, 0, 198.7, 110.5, 0, 0, 1.0])
        d = np.array([-0.37, 0.15, 0.001, -0.002, 0.0])
        kw = dict(header=hdr(ev["t"][0]), height=size[1], width=size[0],
                  distortion_model="plumb_bob", binning_x=0, binning_y=0,
                  roi=ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
        if ros2:
            kw.update(d=d, k=k, r=np.eye(3).ravel(), p=np.zeros(12))
        else:
            kw.update(D=d, K=k, R=np.eye(3).ravel(), P=np.zeros(12))
        m = CI(**kw)
        msgs.append(("/dvs/camera_info", CI.__msgtype__, int(ev["t"][0]) * 1000, m))
    for name, mt in extra_topics:
        msgs.append((name, mt, int(ev["t"][0]) * 1000, None))
    _write_bag(path, ros2, store, [(name, mt, t_ns, None if m is None else ser(m, mt))
                                   for name, mt, t_ns, m in msgs])
    return path


def _write_bag(path, ros2, store, msgs):
    """A ROS 2 bag folder or ROS 1 bag at ``path`` holding ``msgs`` (topic, message type, time
    in ns, serialised bytes, or None for a topic with no message), in time order."""
    if ros2:
        from rosbags.rosbag2 import Writer
        w = Writer(path, version=8)
    else:
        from rosbags.rosbag1 import Writer
        w = Writer(path)
    with w:
        conns = {}
        for name, mt, t_ns, raw in sorted(msgs, key=lambda m: m[2]):
            if name not in conns:
                conns[name] = w.add_connection(name, mt, typestore=store)
            if raw is not None:
                w.write(conns[name], t_ns, raw)


def _all(rec, n=1 << 18):
    chunks = list(rec.chunks(n))
    return np.concatenate([c.events for c in chunks]), chunks


@pytest.mark.parametrize("ros2", [False, True], ids=["ros1", "ros2"])
def test_events_imu_camera_round_trip(tmp_path, ros2):
    ev = _events(2500)
    imu = [(T0 * 1_000_000 + 1000 * i + 7, (0.01 * i, -0.02, 0.5)) for i in range(50)]
    path = write_bag(tmp_path / ("b" if ros2 else "b.bag"), ev, ros2=ros2, imu=imu)
    assert is_rosbag(path) and detect_format(path) == "rosbag"
    rec = open_recording(path)
    assert isinstance(rec, RosbagRecording) and rec.topic == "/dvs/events"
    got, chunks = _all(rec)
    assert np.array_equal(got, ev)
    assert (rec.width, rec.height) == (240, 180)
    cam = rec.camera()
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (240, 180, 199.1, 198.7,
                                                                       132.2, 110.5)
    assert cam.dist == (-0.37, 0.15, 0.001, -0.002, 0.0)
    m = rec.imu()
    assert np.array_equal(m.t_us, [t for t, _ in imu])
    assert np.allclose(m.gyro, [g for _, g in imu])
    assert np.allclose(m.accel, [[0, 0, 1.0]] * 50)
    assert np.array_equal(read_imu(path).t_us, m.t_us)


def test_chunking_and_origins(tmp_path):
    ev = _events(2500, seed=3)
    rec = open_recording(write_bag(tmp_path / "c.bag", ev, per_msg=333))
    got, chunks = _all(rec, 400)
    assert np.array_equal(got, ev)
    assert [len(c.events) for c in chunks] == [400] * 6 + [100]
    assert np.array_equal(np.concatenate([c.origin for c in chunks]), np.arange(2500))
    assert rec.where(17) == f"{rec.path}: /dvs/events event 17"


def test_extension_does_not_decide(tmp_path):
    path = write_bag(tmp_path / "c.bag", _events(10))
    other = tmp_path / "recording.dat.bak"
    other.write_bytes(path.read_bytes())
    rec = open_recording(other)
    assert rec.format == "rosbag" and np.array_equal(_all(rec)[0], _events(10))


def test_prophesee_messages_topic_choice_and_no_camera(tmp_path):
    ev = _events(300)
    path = write_bag(tmp_path / "p.bag", ev, pkg="prophesee_event_msgs",
                     topic="/prophesee/camera/cd_events_buffer", camera=False, size=(640, 480))
    rec = open_recording(path)
    assert rec.topic == "/prophesee/camera/cd_events_buffer"
    assert np.array_equal(_all(rec)[0], ev)
    assert (rec.camera().width, rec.camera().fx) == (640, None)
    assert rec.imu() is None


def test_stereo_first_topic_and_choice(tmp_path):
    store_path = tmp_path / "s.bag"
    a, b = _events(100, 1), _events(120, 2)
    # two event topics in one bag: write them as one bag with two connections
    from rosbags.rosbag1 import Writer
    store = _store(False)
    T = store.types
    Ev, Arr = T["dvs_msgs/msg/Event"], T["dvs_msgs/msg/EventArray"]
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    with Writer(store_path) as w:
        for topic, ev in (("/davis/right/events", b), ("/davis/left/events", a)):
            c = w.add_connection(topic, Arr.__msgtype__, typestore=store)
            es = [Ev(x=int(e["x"]), y=int(e["y"]),
                     ts=Time(sec=int(e["t"]) // 10**6, nanosec=int(e["t"]) % 10**6 * 1000),
                     polarity=bool(e["p"])) for e in ev]
            m = Arr(header=Header(seq=0, stamp=Time(sec=T0, nanosec=0), frame_id=""),
                    height=180, width=240, events=es)
            w.write(c, T0 * 10**9, store.serialize_ros1(m, Arr.__msgtype__))
    rec = RosbagRecording(store_path)
    assert rec.topic == "/davis/left/events"
    assert rec.event_topics == ["/davis/left/events", "/davis/right/events"]
    assert np.array_equal(_all(rec)[0], a)
    assert np.array_equal(_all(RosbagRecording(store_path, "/davis/right/events"))[0], b)


def test_errors(tmp_path):
    path = write_bag(tmp_path / "e.bag", _events(3000), per_msg=1000)
    with pytest.raises(InputError) as e:
        RosbagRecording(path, "/nope")
    assert str(e.value) == (f"{path}: no topic '/nope'; topics: /dvs/camera_info "
                            f"(sensor_msgs/msg/CameraInfo), /dvs/events (dvs_msgs/msg/EventArray)")
    with pytest.raises(InputError) as e:
        RosbagRecording(path, "/dvs/camera_info")
    assert str(e.value) == (f"{path}: topic '/dvs/camera_info' is sensor_msgs/msg/CameraInfo, "
                            f"not an event topic (dvs_msgs/msg/EventArray, "
                            f"prophesee_event_msgs/msg/EventArray, "
                            f"event_camera_msgs/msg/EventPacket)")
    noev = tmp_path / "n.bag"
    from rosbags.rosbag1 import Writer
    with Writer(noev) as w:
        w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=_store(False))
    with pytest.raises(InputError) as e:
        open_recording(noev)
    assert str(e.value) == (f"{noev}: no event topic (dvs_msgs/msg/EventArray, "
                            f"prophesee_event_msgs/msg/EventArray, "
                            f"event_camera_msgs/msg/EventPacket); topics: /imu "
                            f"(sensor_msgs/msg/Imu)")
    # truncated: the header survives, the data does not
    cut = tmp_path / "cut.bag"
    cut.write_bytes(path.read_bytes()[:len(path.read_bytes()) // 2])
    with pytest.raises(InputError) as e:
        list(RosbagRecording(cut).chunks())
    assert str(e.value).startswith(f"{cut}: cannot read ROS bag (")
    assert "\n" not in str(e.value)


def test_corrupt_message_keeps_events_before(tmp_path):
    """A message whose length does not match its event count fails with the message named,
    after the messages before it were yielded."""
    ev = _events(300)
    path = write_bag(tmp_path / "m.bag", ev, per_msg=100, camera=False)
    rec = RosbagRecording(path)
    good = rec._decode_ros1

    def bad(raw, index):
        return good(raw[:-1] if index == 2 else raw, index)

    rec._decode_ros1 = bad      # the third message loses its last byte
    got = []
    with pytest.raises(InputError) as e:
        for c in rec.chunks(50):
            got.append(c.events)
    assert np.array_equal(np.concatenate(got), ev[:200])
    assert str(e.value) == (f"{path}: /dvs/events message 2: 1330 bytes do not hold 100 "
                            f"events of 13 bytes (not a dvs_msgs/Event array)")


def test_cli_topic_sensor_options(tmp_path, capsys):
    """`detect` reads a bag (its IMU and intrinsics too), and --topic / --sensor are checked
    with one-line errors."""
    from evcollide.host.cli import main
    ev = _events(3000)
    bag = write_bag(tmp_path / "d.bag", ev, imu=[(int(ev["t"][0]) + 1000 * i, (0.0, 0.0, 0.0))
                                                 for i in range(2100)])
    out = tmp_path / "d.json"
    assert main(["detect", str(bag), "--json", str(out), "--topic", "/dvs/events"]) == 0
    import json
    doc = json.loads(out.read_text())
    assert doc["summary"]["events"] == 3000
    txt = tmp_path / "e.txt"
    txt.write_text("1 2 3 1\n")
    for argv, msg in (
            ([str(bag), "--topic", "/nope"], f"{bag}: no topic '/nope'; topics: "),
            ([str(txt), "--topic", "/dvs/events"],
             f"option --topic: names a ROS bag topic; {txt} is dissertation"),
            ([str(bag), "--sensor", "DAVIS240"],
             f"option --sensor: names the sensor of an AEDAT 2.0 / 3.x file; {bag} is rosbag")):
        capsys.readouterr()
        assert main(["detect", *argv]) == 2
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and "Traceback" not in err, err
        assert lines[0].startswith(f"evcollide: error: {msg}"), lines[0]


def test_ros2_cdr_fast_path_equals_the_deserialiser():
    # ROS 2 event arrays are decoded with NumPy (13 bytes for the first event, 16 with the CDR
    # padding after): equal to rosbags' deserialiser for every count and frame_id length (the
    # string's length moves the array's alignment); bytes of another layout fall back (None)
    from evcollide.host.readers.rosbag import _ros2_events
    store = _store(True)
    T = store.types
    Ev, Arr = T["dvs_msgs/msg/Event"], T["dvs_msgs/msg/EventArray"]
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    rng = np.random.default_rng(9)
    for n in (0, 1, 2, 3, 40):
        for fid in ("", "c", "ca", "cam", "camera_left"):
            es = [Ev(x=int(rng.integers(640)), y=int(rng.integers(480)),
                     ts=Time(sec=int(rng.integers(2**31)),
                             nanosec=int(rng.integers(10**6)) * 1000),
                     polarity=bool(rng.integers(2))) for _ in range(n)]
            raw = store.serialize_cdr(Arr(header=Header(stamp=Time(sec=1, nanosec=2),
                                                        frame_id=fid),
                                          height=480, width=640, events=es), Arr.__msgtype__)
            ev, h, w = _ros2_events(raw)
            m = store.deserialize_cdr(raw, Arr.__msgtype__)
            assert (h, w) == (m.height, m.width) == (480, 640)
            assert ev["x"].tolist() == [e.x for e in m.events], (n, fid)
            assert ev["y"].tolist() == [e.y for e in m.events], (n, fid)
            assert ev["p"].tolist() == [int(e.polarity) for e in m.events], (n, fid)
            assert ev["t"].tolist() == [e.ts.sec * 10**6 + e.ts.nanosec // 1000
                                        for e in m.events], (n, fid)
            assert _ros2_events(raw[:-1]) is None and _ros2_events(b"\x01\x00" + raw[2:]) is None


# --------------------------------------------------------------------------------------------
# event_camera_msgs/EventPacket (metavision_driver: "evt3"; libcaer_driver's older "mono")

PACKET = ("std_msgs/Header header\nuint32 height\nuint32 width\nuint64 seq\nuint64 time_base\n"
          "string encoding\nbool is_bigendian\nuint8[] events\n")
PACKET_T = "event_camera_msgs/msg/EventPacket"
PTOPIC = "/event_camera/events"
S0 = 16_700_000            # sensor time (us) of the first event: the 24-bit time wraps at 2**24
OFFSET = T0 * 1_000_000 - S0   # ROS time minus sensor time of the bags written here
SUB_US = 789               # nanoseconds below the microsecond in every header.stamp


def _pstore(ros2: bool):
    store = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(PACKET, PACKET_T))
    return store


def _packet_raw(store, ros2, stamp_ns, payload, encoding="evt3", size=(640, 480), seq=0,
                time_base=0, big=False, frame_id="evk4", little_endian=True):
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    st = Time(sec=int(stamp_ns) // 10**9, nanosec=int(stamp_ns) % 10**9)
    hdr = Header(stamp=st, frame_id=frame_id) if ros2 else Header(seq=seq, stamp=st,
                                                                   frame_id=frame_id)
    m = T[PACKET_T](header=hdr, height=size[1], width=size[0], seq=seq, time_base=time_base,
                    encoding=encoding, is_bigendian=big,
                    events=np.frombuffer(bytes(payload), np.uint8))
    if ros2:
        return store.serialize_cdr(m, PACKET_T, little_endian=little_endian)
    return store.serialize_ros1(m, PACKET_T)


def write_packet_bag(path, packets, *, ros2=False, topic=PTOPIC, size=(640, 480), imu=None,
                     raw_override=None):
    """A bag of EventPacket messages on ``topic``: ``packets`` = dicts with ``stamp_ns``,
    ``payload`` and optionally ``encoding``, ``time_base``, ``big``; ``imu``: (t_us, gyro)
    rows on /imu (sensor_msgs/Imu, stamped on the ROS clock); ``raw_override``: {index:
    bytes} written instead of the serialised message (a cut message)."""
    store = _pstore(ros2)
    T = store.types
    msgs = []
    for i, pk in enumerate(packets):
        raw = _packet_raw(store, ros2, pk["stamp_ns"], pk["payload"], pk.get("encoding", "evt3"),
                          size, i, pk.get("time_base", 0), pk.get("big", False))
        if raw_override and i in raw_override:
            raw = raw_override[i](raw)
        msgs.append((topic, PACKET_T, int(pk["stamp_ns"]) + 1000, raw))
    if imu is not None:
        Imu, V3, Q = (T["sensor_msgs/msg/Imu"], T["geometry_msgs/msg/Vector3"],
                      T["geometry_msgs/msg/Quaternion"])
        Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
        z9 = np.zeros(9)
        ser = store.serialize_cdr if ros2 else store.serialize_ros1
        for i, (t, g) in enumerate(imu):
            st = Time(sec=int(t) // 10**6, nanosec=int(t) % 10**6 * 1000)
            hdr = Header(stamp=st, frame_id="imu") if ros2 else Header(seq=i, stamp=st,
                                                                       frame_id="imu")
            m = Imu(header=hdr, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=z9, angular_velocity=V3(x=g[0], y=g[1], z=g[2]),
                    angular_velocity_covariance=z9,
                    linear_acceleration=V3(x=0.0, y=0.0, z=9.80665),
                    linear_acceleration_covariance=z9)
            msgs.append(("/imu", Imu.__msgtype__, int(t) * 1000, ser(m, Imu.__msgtype__)))
    _write_bag(path, ros2, store, msgs)
    return path


def sensor_events(n_groups=900, seed=5):
    """A known event list on the sensor clock (t from S0, across the 24-bit wrap at 2**24 us):
    single events and runs of one time, row and polarity inside a 12-column block (which
    encode_evt3 writes as VECT_BASE_X + VECT_12)."""
    from evcollide.golden.types import EVENT_DTYPE
    rng = np.random.default_rng(seed)
    rows = []
    t = S0
    for _ in range(n_groups):
        t += int(rng.integers(0, 400))
        y, p = int(rng.integers(0, 480)), int(rng.integers(0, 2))
        if rng.random() < 0.4:
            blk = int(rng.integers(0, 50)) * 12
            xs = np.sort(rng.choice(12, int(rng.integers(2, 7)), replace=False)) + blk
        else:
            xs = [int(rng.integers(0, 640))]
        rows += [(t, int(x), y, p) for x in xs]
    ev = np.zeros(len(rows), EVENT_DTYPE)
    ev["t"], ev["x"], ev["y"], ev["p"] = np.array(rows).T
    return ev


def evt3_stream(seed=5):
    """``(words, events, where)``: EVT 3.0 words of :func:`sensor_events` (golden encoder)
    with two words before the first TIME_HIGH, EXT_TRIGGER words sprinkled in (skipped) and a
    hand-made VECT_BASE_X + VECT_8 after a single event (its 3 events added to the list at
    that place); ``where``: word indices to split at (between TIME_HIGH and TIME_LOW,
    VECT_BASE_X and VECT_12, VECT_BASE_X and VECT_8, ADDR_Y and ADDR_X)."""
    from evcollide.golden.evt3 import encode_evt3
    from evcollide.golden.types import EVENT_DTYPE
    from evcollide.host.readers.evt import decode_evt3_indexed
    ev = sensor_events(seed=seed)
    words = encode_evt3(ev)
    _, wi, _, _ = decode_evt3_indexed(words)
    typ = words >> 12
    singles = np.flatnonzero(typ[wi] == 0x2)
    k = int(singles[len(singles) // 2])                   # a single event mid-stream
    at = int(wi[k]) + 1
    words = np.concatenate([words[:at], np.array([0x3000 | (1 << 11) | 600, 0x5000 | 0b10000101],
                                                 np.uint16), words[at:]])
    extra = np.zeros(3, EVENT_DTYPE)
    extra["t"], extra["y"], extra["p"], extra["x"] = ev["t"][k], ev["y"][k], 1, [600, 602, 607]
    ev = np.concatenate([ev[:k + 1], extra, ev[k + 1:]])
    rng = np.random.default_rng(seed + 1)
    for pos in sorted(rng.choice(np.arange(1, words.shape[0]), 15, replace=False))[::-1]:
        words = np.insert(words, pos, np.uint16(0xA000 | int(rng.integers(0, 4096))))
    words = np.concatenate([np.array([0x9999, 0x2005], np.uint16), words])
    typ = (words >> 12).astype(np.int64)
    nxt = np.r_[typ[1:], -1]
    where = [int(np.flatnonzero((typ == 0x8) & (nxt == 0x6))[3]) + 1,
             int(np.flatnonzero((typ == 0x3) & (nxt == 0x4))[5]) + 1,
             int(np.flatnonzero((typ == 0x3) & (nxt == 0x5))[0]) + 1,
             int(np.flatnonzero((typ == 0x0) & (nxt == 0x2))[7]) + 1]
    return words.astype(np.uint16), ev, where


def split_packets(words, where, n_random=40, seed=0):
    """Packets (word arrays) of ``words`` cut at ``where``, at random places, and with one
    empty packet."""
    rng = np.random.default_rng(seed)
    cuts = sorted(set(where) | set(int(c) for c in rng.integers(1, words.shape[0], n_random)))
    parts = np.split(words, cuts)
    return parts[:5] + [words[:0]] + parts[5:]


def packets_of(parts, ev_packet, ev_sensor, jitter_us=None):
    """Packet dicts for word arrays ``parts``: header.stamp = ROS time of the packet's first
    event (sensor time + OFFSET; + ``jitter_us[k]``) plus SUB_US ns; packets without events
    get the previous stamp."""
    out, stamp = [], (int(ev_sensor[0]) + OFFSET) * 1000
    for k, part in enumerate(parts):
        mine = np.flatnonzero(ev_packet == k)
        if mine.shape[0]:
            j = 0 if jitter_us is None else int(jitter_us[k])
            stamp = (int(ev_sensor[mine[0]]) + OFFSET + j) * 1000 + SUB_US
        out.append(dict(stamp_ns=stamp, payload=np.asarray(part, "<u2").tobytes()))
    return out


def packet_of_events(words, parts):
    """For each event of ``words`` (as the project's decoder emits them), its packet index."""
    from evcollide.host.readers.evt import decode_evt3_indexed
    _, wi, _, _ = decode_evt3_indexed(words)
    starts = np.cumsum([0] + [p.shape[0] for p in parts])[:-1]
    return np.searchsorted(starts, wi, side="right") - 1


@pytest.mark.parametrize("ros2", [False, True], ids=["ros1", "ros2"])
@pytest.mark.parametrize("batch", [None, 1], ids=["batched", "one_packet_a_batch"])
def test_event_packet_evt3_split_anywhere(tmp_path, monkeypatch, ros2, batch):
    """EVT 3.0 cut into packets at awkward places (inside vectors, between TIME_HIGH and
    TIME_LOW, an empty packet) reads back as the known event list on the ROS clock, the
    IMU on the same clock, the frame size from the packets."""
    import evcollide.host.readers.rosbag as rb
    if batch is not None:
        monkeypatch.setattr(rb, "_BATCH_BYTES", batch)
    words, ev, where = evt3_stream()
    parts = split_packets(words, where)
    pk = packet_of_events(words, parts)
    want = ev.copy()
    want["t"] += OFFSET
    imu = [(int(want["t"][0]) + 1000 * i, (0.01 * i, -0.02, 0.5)) for i in range(300)]
    path = write_packet_bag(tmp_path / ("p" if ros2 else "p.bag"),
                            packets_of(parts, pk, ev["t"]), ros2=ros2, imu=imu)
    assert detect_format(path) == "rosbag"
    rec = open_recording(path)
    assert isinstance(rec, RosbagRecording) and rec.topic == PTOPIC and rec.packets
    assert (rec.width, rec.height) == (640, 480)
    assert (rec.camera().width, rec.camera().height, rec.camera().fx) == (640, 480, None)
    got, chunks = _all(rec, 700)
    assert got.dtype == want.dtype and got.shape == want.shape
    for f in ("t", "x", "y", "p"):
        assert np.array_equal(got[f], want[f]), f
    assert np.array_equal(np.concatenate([c.origin for c in chunks]), np.arange(len(want)))
    assert rec.counters.triggers == 15 and rec.counters.time_wraps == 1
    assert rec.counters.before_start == 2 and rec.counters.events == len(want)
    m = rec.imu()
    assert np.array_equal(m.t_us, [t for t, _ in imu]) and m.t_us[0] == got["t"][0]


@pytest.mark.parametrize("ros2", [False, True], ids=["ros1", "ros2"])
def test_event_packet_evt3_time_is_anchored_per_packet(tmp_path, ros2):
    """t = header.stamp (us) + sensor time - sensor time of the packet's first event: a host
    jitter of a packet's stamp moves exactly that packet's events."""
    words, ev, where = evt3_stream(seed=8)
    parts = split_packets(words, where, n_random=25, seed=3)
    pk = packet_of_events(words, parts)
    jitter = np.random.default_rng(1).integers(-300, 300, len(parts))
    path = write_packet_bag(tmp_path / ("j" if ros2 else "j.bag"),
                            packets_of(parts, pk, ev["t"], jitter), ros2=ros2)
    got = _all(RosbagRecording(path))[0]
    assert np.array_equal(got["t"], ev["t"] + OFFSET + jitter[pk])
    assert np.array_equal(got["x"], ev["x"]) and np.array_equal(got["y"], ev["y"])


@pytest.mark.parametrize("ros2", [False, True], ids=["ros1", "ros2"])
def test_event_packet_mono(tmp_path, ros2):
    """"mono": 64-bit words (polarity bit 63, y 48..62, x 32..47, dt ns 0..31) in the order of
    is_bigendian; t = (header.stamp + dt) // 1000 us; time_base (sensor time) not used."""
    ev = sensor_events(n_groups=700, seed=2)
    ev["t"] += OFFSET
    e_ns = ev["t"] * 1000 + 500                          # events at +500 ns
    bounds = [0, 100, 101, 101, 900, 1400, len(ev)]      # one empty packet
    packets = []
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        stamp = int(e_ns[a]) - 123 if b > a else int(e_ns[a - 1])
        dt = (e_ns[a:b] - stamp).astype(np.uint64)
        w = ((ev["p"][a:b].astype(np.uint64) << np.uint64(63))
             | (ev["y"][a:b].astype(np.uint64) << np.uint64(48))
             | (ev["x"][a:b].astype(np.uint64) << np.uint64(32)) | dt)
        big = k == 4
        packets.append(dict(stamp_ns=stamp, encoding="mono", big=big, time_base=77_000 + k,
                            payload=w.astype(">u8" if big else "<u8").tobytes()))
    path = write_packet_bag(tmp_path / ("m" if ros2 else "m.bag"), packets, ros2=ros2,
                            size=(346, 260))
    rec = open_recording(path)
    assert (rec.width, rec.height) == (346, 260)
    got = _all(rec, 300)[0]
    for f in ("t", "x", "y", "p"):
        assert np.array_equal(got[f], ev[f]), f


@pytest.mark.parametrize("ros2", [False, True], ids=["ros1", "ros2"])
def test_event_packet_refused_encodings(tmp_path, ros2):
    words, ev, where = evt3_stream()
    parts = split_packets(words, where, n_random=6)
    pk = packet_of_events(words, parts)
    packets = packets_of(parts, pk, ev["t"])
    first = [dict(packets[0], encoding="evt2")] + packets[1:]
    path = write_packet_bag(tmp_path / ("a" if ros2 else "a.bag"), first, ros2=ros2)
    with pytest.raises(InputError) as e:
        open_recording(path)                     # the first packet decides at once
    assert str(e.value) == (f"{path}: {PTOPIC} message 0: encoding 'evt2' is not "
                            f"supported (supported: evt3, mono, libcaer_cmp, libcaer)")
    later = packets[:3] + [dict(packets[3], encoding="trigger")] + packets[4:]
    path = write_packet_bag(tmp_path / ("b" if ros2 else "b.bag"), later, ros2=ros2)
    rec = open_recording(path)
    got = []
    with pytest.raises(InputError) as e:
        for c in rec.chunks(100):
            got.append(c.events)
    assert str(e.value) == (f"{path}: {PTOPIC} message 3: encoding 'trigger' is not "
                            f"supported (supported: evt3, mono, libcaer_cmp, libcaer)")
    assert np.array_equal(np.concatenate(got)["x"], ev["x"][pk < 3])


@pytest.mark.parametrize("ros2", [False, True], ids=["ros1", "ros2"])
def test_event_packet_cut_payload(tmp_path, ros2):
    """An EVT 3.0 payload of an odd byte count, and a message cut inside its events array:
    one-line errors naming bag, topic and message, after the events of the packets before."""
    words, ev, where = evt3_stream()
    parts = split_packets(words, where, n_random=8)
    pk = packet_of_events(words, parts)
    packets = packets_of(parts, pk, ev["t"])
    n2 = len(packets[2]["payload"])
    odd = packets[:2] + [dict(packets[2], payload=packets[2]["payload"][:-1])] + packets[3:]
    path = write_packet_bag(tmp_path / ("o" if ros2 else "o.bag"), odd, ros2=ros2)
    got = []
    with pytest.raises(InputError) as e:
        for c in open_recording(path).chunks():
            got.append(c.events)
    assert str(e.value) == (f"{path}: {PTOPIC} message 2: evt3 payload of {n2 - 1} bytes is "
                            f"not a whole number of 16-bit EVT 3.0 words (truncated)")
    assert np.array_equal(np.concatenate(got)["t"], ev["t"][pk < 2] + OFFSET)
    n4 = len(packets[4]["payload"])
    path = write_packet_bag(tmp_path / ("c" if ros2 else "c.bag"), packets, ros2=ros2,
                            raw_override={4: lambda raw: raw[:-(n4 // 2)]})
    got = []
    with pytest.raises(InputError) as e:
        for c in open_recording(path).chunks():
            got.append(c.events)
    msg = str(e.value)
    assert msg == (f"{path}: {PTOPIC} message 4: truncated events: declares {n4} bytes, "
                   f"{n4 - n4 // 2} present (not an event_camera_msgs/EventPacket)"), msg
    assert "\n" not in msg
    assert np.array_equal(np.concatenate(got)["t"], ev["t"][pk < 4] + OFFSET)
    mono = [dict(stamp_ns=T0 * 10**9, encoding="mono", payload=bytes(8 * 5 + 3))]
    path = write_packet_bag(tmp_path / ("d" if ros2 else "d.bag"), mono, ros2=ros2)
    with pytest.raises(InputError) as e:
        open_recording(path)
    assert str(e.value) == (f"{path}: {PTOPIC} message 0: mono payload of 43 bytes is not a "
                            f"whole number of 8-byte mono events (truncated)")


def test_event_packet_and_event_array_topics(tmp_path):
    """A bag with a dvs_msgs topic and an EventPacket topic: both are event topics, the first
    in name order by default, the other by topic=; IMU-less and CameraInfo-less."""
    words, ev, where = evt3_stream()
    parts = split_packets(words, where, n_random=5)
    pk = packet_of_events(words, parts)
    path = tmp_path / "two.bag"
    store = _pstore(False)
    arr = _store(False)
    T = arr.types
    Ev, Arr = T["dvs_msgs/msg/Event"], T["dvs_msgs/msg/EventArray"]
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    dvs = _events(50, 4)
    from rosbags.rosbag1 import Writer
    with Writer(path) as w:
        c1 = w.add_connection("/zz/dvs/events", Arr.__msgtype__, typestore=arr)
        es = [Ev(x=int(e["x"]), y=int(e["y"]),
                 ts=Time(sec=int(e["t"]) // 10**6, nanosec=int(e["t"]) % 10**6 * 1000),
                 polarity=bool(e["p"])) for e in dvs]
        w.write(c1, T0 * 10**9, arr.serialize_ros1(
            Arr(header=Header(seq=0, stamp=Time(sec=T0, nanosec=0), frame_id=""), height=180,
                width=240, events=es), Arr.__msgtype__))
        c2 = w.add_connection(PTOPIC, PACKET_T, typestore=store)
        for i, p in enumerate(packets_of(parts, pk, ev["t"])):
            w.write(c2, T0 * 10**9 + i, _packet_raw(store, False, p["stamp_ns"], p["payload"]))
    rec = RosbagRecording(path)
    assert rec.event_topics == [PTOPIC, "/zz/dvs/events"] and rec.topic == PTOPIC
    assert np.array_equal(_all(rec)[0]["t"], ev["t"] + OFFSET)
    other = RosbagRecording(path, "/zz/dvs/events")
    assert not other.packets and (other.width, other.height) == (240, 180)
    assert np.array_equal(_all(other)[0], dvs)


def test_event_packet_parser_equals_the_deserialiser():
    """The NumPy field reader of EventPacket (ROS 1 packed; ROS 2 CDR of both byte orders,
    whose alignment moves with the frame_id and encoding lengths) agrees with rosbags'
    deserialiser; cut bytes are refused with the field named."""
    from evcollide.host.readers.rosbag import _packet_ros1, _packet_ros2
    rng = np.random.default_rng(4)
    for ros2, le in ((False, True), (True, True), (True, False)):
        store = _pstore(ros2)
        parse = _packet_ros2 if ros2 else _packet_ros1
        for fid in ("", "c", "ca", "cam", "camer", "camera_", "camera_left"):
            for enc in ("evt3", "mono", "libcaer", "libcaer_cmp"):
                for n in (0, 1, 2, 4, 7, 8, 64):
                    payload = rng.integers(0, 256, n).astype(np.uint8).tobytes()
                    stamp = int(rng.integers(0, 2**31)) * 10**9 + int(rng.integers(0, 10**9))
                    raw = _packet_raw(store, ros2, stamp, payload, enc, (1280, 720), seq=9,
                                      time_base=2**40 + 3, big=bool(n % 2), frame_id=fid,
                                      little_endian=le)
                    got = parse(raw)
                    m = (store.deserialize_cdr(raw, PACKET_T) if ros2
                         else store.deserialize_ros1(raw, PACKET_T))
                    assert (got.stamp_sec, got.stamp_nsec) == (m.header.stamp.sec,
                                                               m.header.stamp.nanosec)
                    assert (got.height, got.width, got.time_base) == (720, 1280, 2**40 + 3)
                    assert (got.encoding, got.is_bigendian) == (m.encoding, m.is_bigendian)
                    assert bytes(got.events) == bytes(m.events) == payload
                    with pytest.raises(ValueError, match="truncated"):
                        parse(raw[:-4 - (n or 1)])


# --------------------------------------------------------------------------------------------
# libcaer_driver's encodings: "libcaer_cmp" (16-bit tokens) and "libcaer" (8-byte records)

CAER_SIZE = (346, 260)     # DAVIS346: events outside it are dropped from libcaer_cmp packets
HOST_US = T0 * 1_000_000   # the driver's host time (us) at its camera time-stamp reset


def caer_events(n_groups=1500, seed=11):
    """``(s, x, y, p)`` of a known event list on the camera clock (us, from 1000): single
    events and column runs (one time, column and polarity, rows rising, up to 30 rows apart),
    some continuing the rows of the run before them, a few outside the DAVIS346 frame, time
    steps of 0 .. 50 us and some of 4000 .. 9000 us (new TIME_HIGH values)."""
    rng = np.random.default_rng(seed)
    rows = []
    t, last_y, last_p = 1000, 0, 0
    for g in range(n_groups):
        r = rng.random()
        t += 0 if r < 0.3 else int(rng.integers(4000, 9000)) if r > 0.95 else \
            int(rng.integers(1, 50))
        x = 0 if g == 0 else int(rng.integers(346, 2048)) if rng.random() < 0.03 else \
            int(rng.integers(0, 346))
        p = int(rng.integers(0, 2))
        kind = rng.random()
        if kind < 0.45:
            ys = [int(rng.integers(260, 2048)) if rng.random() < 0.03 else
                  int(rng.integers(0, 260))]
        else:
            if kind < 0.6:
                p, y0 = last_p, min(last_y + 1 + int(rng.integers(0, 12)), 2040)
            else:
                y0 = 250 if rng.random() < 0.05 else int(rng.integers(0, 240))
            span = int(rng.integers(2, 31))
            ys = sorted({y0} | set(int(v) for v in y0 + rng.choice(span, int(rng.integers(
                1, min(span, 9))), replace=False)))
            ys = [y for y in ys if y <= 2047]
            last_y, last_p = ys[-1], p
        rows += [(t, x, y, p) for y in ys]
    a = np.array(rows, dtype=np.int64)
    return a[:, 0], a[:, 1], a[:, 2], a[:, 3]


def cmp_encode(packets):
    """libcaer_cmp words (np.uint16) of each packet, written from the token layout: a packet is
    a list of ``(off_us, x, y, p)`` rows in the order the decoder is to emit them. The time
    (TIME_HIGH, TIME_LOW) starts at 0 in every packet and a token is written only when its
    value changes; the column (ADDR_X) and the vector base row and polarity carry over from
    packet to packet (0 at the start). A run of rows of one time, column and polarity with y
    rising is written as VECT_8 words, reusing the current base when the run starts less than
    16 rows after it with its polarity (which may need a VECT_8 without bits), else after a
    VECT_BASE_Y at the run's first row; a lone event as ADDR_Y, or as a one-bit VECT_8 where
    the base allows."""
    x_cur = base = pol = 0
    out = []
    for rows in packets:
        words, hi, lo, i = [], 0, 0, 0
        while i < len(rows):
            off, x, y, p = rows[i]
            j = i + 1
            while (j < len(rows) and tuple(rows[j][:2]) == (off, x) and rows[j][3] == p
                   and rows[j][2] > rows[j - 1][2]):
                j += 1
            ys = [int(r[2]) for r in rows[i:j]]
            if off >> 12 != hi:
                hi = off >> 12
                words.append(0x0000 | hi)
            if off & 0xFFF != lo:
                lo = off & 0xFFF
                words.append(0x1000 | lo)
            if x != x_cur:
                x_cur = x
                words.append(0x2000 | x)
            reuse = pol == p and base <= ys[0] < base + (8 if len(ys) == 1 else 16)
            if len(ys) == 1 and not reuse:
                words.append(0x3000 | p << 11 | ys[0])
            else:
                if not reuse:
                    base, pol = ys[0], p
                    words.append(0x4000 | p << 11 | base)
                while ys:
                    words.append(0x5000 | sum(1 << (y - base) for y in ys if y < base + 8))
                    ys = [y for y in ys if y >= base + 8]
                    base += 8
            i = j
        out.append(np.array(words, dtype=np.uint16))
    return out


def caer_packets(encoding, seed=11, n_cuts=60):
    """``(packets, want, n)``: packets of :func:`caer_events` in ``encoding`` as
    libcaer_driver writes them, the events expected back and the number encoded. Cut at
    random events (inside runs too), with one empty packet. The camera clock is reset at
    packet R: before it the driver's host part is 0 (its time before the first reset), from it
    HOST_US, the camera clock restarting at 37 us. libcaer_cmp: ``time_base`` (ns) = host +
    camera time of the packet's first event - ``lead`` + SUB_US (the driver's lead is 0; here
    random from R on, and for packet K such that its last event's offset is 2**24 - 1 us, the
    most libcaer_cmp holds). libcaer: ``time_base`` = host + the camera time's bits from 31
    up, the records holding its low 31 bits; from packet R + 3 on the camera time is moved on
    so that it passes 2**31 us inside packet R + 4. ``header.stamp`` = host arrival (t + 1.5
    ms; not used)."""
    from evcollide.golden.types import EVENT_DTYPE
    s, x, y, p = caer_events(seed=seed)
    n = s.shape[0]
    rng = np.random.default_rng(seed + 1)
    cuts = sorted(set(int(c) for c in rng.integers(1, n, n_cuts)))
    bounds = [0] + cuts[:5] + [cuts[4]] + cuts[5:] + [n]       # packet 5 is empty
    nb = len(bounds) - 1
    R = max(6, nb // 3)
    K = min(nb - 1, R + nb // 4 + 5)
    host = np.zeros(n, dtype=np.int64)
    host[bounds[R]:] = HOST_US
    s = s.copy()
    s[bounds[R]:] += 37 - s[bounds[R]]
    if encoding == "libcaer":
        i = next(i for i in range(bounds[R + 4] + 1, bounds[R + 5]) if s[i] > s[i - 1])
        s[bounds[R + 3]:] += 2**31 - s[i]
    packets, rows_of = [], []
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        if b == a:
            packets.append(dict(packets[-1], payload=b""))
            rows_of.append([])
            continue
        stamp = (int(host[a] + s[a]) + 1500) * 1000 + SUB_US
        if encoding == "libcaer":
            rec = np.zeros(b - a, dtype=[("data", "<u4"), ("ts", "<i4")])
            rec["data"] = (x[a:b] << 17 | y[a:b] << 2 | p[a:b] << 1
                           | (np.arange(a, b) % 5 != 0))          # valid bit: ignored
            rec["ts"] = s[a:b] & (2**31 - 1)
            tb = (int(host[a]) + (int(s[a]) >> 31 << 31)) * 1000 + SUB_US
            packets.append(dict(encoding=encoding, time_base=tb, payload=rec.tobytes(),
                                stamp_ns=stamp))
            continue
        lead = (2**24 - 1 - int(s[b - 1] - s[a]) if k == K else
                int(rng.integers(0, 5000)) if k >= R else 0)
        first_us = int(s[a]) - lead
        rows_of.append([(int(s[i]) - first_us, int(x[i]), int(y[i]), int(p[i]))
                        for i in range(a, b)])
        packets.append(dict(encoding=encoding, time_base=(int(host[a]) + first_us) * 1000
                            + SUB_US, stamp_ns=stamp))
    if encoding == "libcaer_cmp":
        for pk, rows, w in zip(packets, rows_of, cmp_encode(rows_of)):
            pk.update(payload=w.astype("<u2").tobytes(), words=w, rows=rows)
    want = np.zeros(n, dtype=EVENT_DTYPE)
    want["t"], want["x"], want["y"], want["p"] = host + s, x, y, p
    if encoding == "libcaer_cmp":
        want = want[(want["x"] < CAER_SIZE[0]) & (want["y"] < CAER_SIZE[1])]
    return packets, want, n


@pytest.mark.parametrize("ros2", [False, True], ids=["ros1", "ros2"])
@pytest.mark.parametrize("batch", [None, 1], ids=["batched", "one_packet_a_batch"])
def test_event_packet_libcaer_cmp(tmp_path, monkeypatch, ros2, batch):
    """libcaer_cmp packets (runs as VECT_8 words, a base reused across runs and packets, empty
    VECT_8 words, the column carried into the next packet, offsets up to 2**24 - 1 us, a
    camera time-stamp reset, events outside the frame) read back exactly as the encoded
    events on the sensor clock: time_base // 1000 + offset, whatever the batching."""
    import evcollide.host.readers.rosbag as rb
    if batch is not None:
        monkeypatch.setattr(rb, "_BATCH_BYTES", batch)
    packets, want, n = caer_packets("libcaer_cmp")
    # the stream does hold the cases named above
    words = [pk["words"] for pk in packets]
    code = [w.astype(np.int64) >> 12 for w in words]
    allw = np.concatenate(words).astype(np.int64)
    allc = allw >> 12
    prev = np.r_[-1, allc[:-1]]
    assert np.count_nonzero((allc == 5) & (prev != 4) & (prev != 5)) > 20   # base reused
    assert np.count_nonzero((allc == 5) & ((allw & 0xFF) == 0)) > 5         # empty VECT_8
    assert sum(1 for c in code if c.shape[0] and 5 in c and
               not (c[:np.flatnonzero(c == 5)[0]] == 4).any()) >= 1      # base from before
    assert sum(1 for c in code if (c == 3).any() or (c == 5).any()
               if not (c[:np.flatnonzero((c == 3) | (c == 5))[0]] == 2).any()) >= 2  # column
    assert any(((w >> 12) == 0).any() and (w == 0x0FFF).any() and (w == 0x1FFF).any()
               for w in words)                                           # offset 2**24 - 1
    assert n - want.shape[0] > 20                                        # outside the frame
    path = write_packet_bag(tmp_path / ("c" if ros2 else "c.bag"), packets, ros2=ros2,
                            size=CAER_SIZE)
    rec = open_recording(path)
    assert rec.packets and (rec.width, rec.height) == CAER_SIZE
    got, chunks = _all(rec, 500)
    assert got.dtype == want.dtype and got.shape == want.shape
    for f in ("t", "x", "y", "p"):
        assert np.array_equal(got[f], want[f]), f
    assert np.array_equal(np.concatenate([c.origin for c in chunks]), np.arange(len(want)))
    assert rec.outside_frame == n - want.shape[0]
    assert got["t"][0] < 10**7 and got["t"][-1] > HOST_US          # before / after the reset


def test_libcaer_cmp_tokens_by_hand():
    """The token rules on a hand-written stream: TIME_HIGH / TIME_LOW each keep the other
    half, both restart at 0 in a new packet; ADDR_Y's polarity is its own; VECT_8 rows from
    the base, the base moving 8 rows per VECT_8 (also one without bits) and on into the next
    packet with the column and vector polarity; sub-microsecond time_base rounds down."""
    from evcollide.host.readers.rosbag import _CmpState, _libcaer_cmp_events
    p0 = [0x2000 | 7, 0x3000 | 1 << 11 | 3,                  # x 7; (7, 3) ON at 0
          0x1000 | 5, 0x4000 | 1 << 11 | 100, 0x5000 | 0b1001,   # t 5; base 100 ON: 100, 103
          0x0000 | 2, 0x5000, 0x5000 | 0x80,                 # t 2*4096+5; (skip 108..115) 123
          0x3000 | 9]                                        # (7, 9) OFF
    p1 = [0x5000 | 0b11, 0x1000 | 0xFFF, 0x2000 | 345, 0x3000 | 259]    # base 124 carried
    w = np.array(p0 + p1, dtype=np.uint16)
    ev, st, out = _libcaer_cmp_events(w, np.array([len(p0), len(p1)]),
                                      np.array([(10**9 + 999) // 1000, 2 * 10**6]),
                                      np.array([346, 346]), np.array([260, 260]), _CmpState())
    assert [tuple(int(v) for v in e) for e in ev] == [
        (10**6, 7, 3, 1), (10**6 + 5, 7, 100, 1), (10**6 + 5, 7, 103, 1),
        (10**6 + 8197, 7, 123, 1), (10**6 + 8197, 7, 9, 0),
        (2 * 10**6, 7, 124, 1), (2 * 10**6, 7, 125, 1), (2 * 10**6 + 4095, 345, 259, 0)]
    assert st == _CmpState(345, 132, 1) and out == 0
    # p1 alone after that: column 345, base 132 and ON come from the state carried in; a
    # frame of 346 x 259 drops the row 259
    ev, st, out = _libcaer_cmp_events(np.array(p1, np.uint16), np.array([len(p1)]),
                                      np.array([0]), np.array([346]), np.array([259]), st)
    assert [tuple(int(v) for v in e) for e in ev] == [(0, 345, 132, 1), (0, 345, 133, 1)]
    assert out == 1 and st == _CmpState(345, 140, 1)


@pytest.mark.parametrize("ros2", [False, True], ids=["ros1", "ros2"])
def test_event_packet_libcaer(tmp_path, ros2):
    """libcaer records (x bits 17..31, y 2..16, polarity bit 1, the valid bit 0 ignored; a
    31-bit us time stamp): t = time_base // 1000 + time stamp + 2**31 per step back inside the
    packet (the rollover inside one packet, time_base carrying bit 31 after it), the camera
    reset, no frame check."""
    packets, want, n = caer_packets("libcaer")
    assert want.shape[0] == n
    ts = [np.frombuffer(pk["payload"], "<i4")[1::2] for pk in packets]
    assert sum(int(np.count_nonzero(np.diff(t) < 0)) for t in ts) == 1   # one rollover
    assert any(pk["time_base"] // 1000 - HOST_US == 2**31 for pk in packets)
    path = write_packet_bag(tmp_path / ("l" if ros2 else "l.bag"), packets, ros2=ros2,
                            size=CAER_SIZE)
    rec = open_recording(path)
    got = _all(rec, 333)[0]
    for f in ("t", "x", "y", "p"):
        assert np.array_equal(got[f], want[f]), f
    assert got["t"][-1] - HOST_US > 2**31


@pytest.mark.parametrize("ros2", [False, True], ids=["ros1", "ros2"])
def test_event_packet_libcaer_bad_payloads(tmp_path, ros2):
    """A libcaer_cmp payload of an odd byte count or with a word of an unknown code, a libcaer
    payload not whole records or with a negative time stamp: one-line errors naming bag,
    topic and message (and the word / record), after the events of the packets before."""
    packets, want, n = caer_packets("libcaer_cmp", n_cuts=12)
    before = np.cumsum([0] + [len(pk["rows"]) for pk in packets])
    rows = np.array([r for pk in packets for r in pk["rows"]])
    kept = np.flatnonzero((rows[:, 1] < CAER_SIZE[0]) & (rows[:, 2] < CAER_SIZE[1]))

    def read(pks, name):
        path = write_packet_bag(tmp_path / (name if ros2 else name + ".bag"), pks, ros2=ros2,
                                size=CAER_SIZE)
        got = []
        with pytest.raises(InputError) as e:
            for c in open_recording(path).chunks(100):
                got.append(c.events)
        msg = str(e.value)
        assert "\n" not in msg
        return path, msg, (np.concatenate(got) if got else want[:0])

    n2 = len(packets[2]["payload"])
    odd = packets[:2] + [dict(packets[2], payload=packets[2]["payload"][:-1])] + packets[3:]
    path, msg, got = read(odd, "o")
    assert msg == (f"{path}: {PTOPIC} message 2: libcaer_cmp payload of {n2 - 1} bytes is not "
                   f"a whole number of 16-bit libcaer_cmp words (truncated)")
    assert np.array_equal(got, want[:np.count_nonzero(kept < before[2])])
    w = packets[3]["words"].copy()
    w[4] = 0x6123
    bad = packets[:3] + [dict(packets[3], payload=w.astype("<u2").tobytes())] + packets[4:]
    path, msg, got = read(bad, "b")
    assert msg == (f"{path}: {PTOPIC} message 3: libcaer_cmp word 4 (0x6123) has code 6, not "
                   f"a libcaer_cmp token (codes 0-5)")
    assert np.array_equal(got, want[:np.count_nonzero(kept < before[3])])
    lpk, lwant, _ = caer_packets("libcaer", n_cuts=12)
    lbefore = [sum(len(pk["payload"]) // 8 for pk in lpk[:k]) for k in range(len(lpk))]
    n1 = len(lpk[1]["payload"])
    cut = lpk[:1] + [dict(lpk[1], payload=lpk[1]["payload"][:-3])] + lpk[2:]
    path, msg, got = read(cut, "lc")
    assert msg == (f"{path}: {PTOPIC} message 1: libcaer payload of {n1 - 3} bytes is not a "
                   f"whole number of 8-byte libcaer polarity events (truncated)")
    assert np.array_equal(got, lwant[:lbefore[1]])
    rec = np.frombuffer(lpk[3]["payload"], [("data", "<u4"), ("ts", "<i4")]).copy()
    rec["ts"][2] = -5
    neg = lpk[:3] + [dict(lpk[3], payload=rec.tobytes())] + lpk[4:]
    path, msg, got = read(neg, "ln")
    assert msg == (f"{path}: {PTOPIC} message 3: libcaer event 2 has the negative time stamp "
                   f"-5 (not a libcaer polarity event)")
    assert np.array_equal(got, lwant[:lbefore[3]])
