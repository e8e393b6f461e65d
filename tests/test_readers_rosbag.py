"""ROS bag reader (host/readers/rosbag.py): ROS 1 and ROS 2 bags written here with rosbags'
own writers, read back: events, frame size, IMU, CameraInfo, topic choice, errors."""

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
    msgs.sort(key=lambda m: m[2])
    if ros2:
        from rosbags.rosbag2 import Writer
        w = Writer(path, version=8)
    else:
        from rosbags.rosbag1 import Writer
        w = Writer(path)
    with w:
        conns = {}
        for name, mt, t_ns, m in msgs:
            if name not in conns:
                conns[name] = w.add_connection(name, mt, typestore=store)
            if m is not None:
                w.write(conns[name], t_ns, ser(m, mt))
    return path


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
                            f"not an event array (dvs_msgs/msg/EventArray, "
                            f"prophesee_event_msgs/msg/EventArray)")
    noev = tmp_path / "n.bag"
    from rosbags.rosbag1 import Writer
    with Writer(noev) as w:
        w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=_store(False))
    with pytest.raises(InputError) as e:
        open_recording(noev)
    assert str(e.value) == (f"{noev}: no event topic (dvs_msgs/msg/EventArray, "
                            f"prophesee_event_msgs/msg/EventArray); topics: /imu "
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
