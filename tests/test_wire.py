import contextlib
import logging
import socket
import struct
import threading

import numpy as np
import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from monospheres_daemon import wire
from monospheres_daemon.geometry import CameraModel, RigidTransform
from monospheres_daemon.mapping.snapshot import MapSnapshot
from monospheres_daemon.vio import Odometry, TrackingStatus, VioFrame
from monospheres_daemon.wire import MessageType, WireDecodeError
from monospheres_daemon.zenoh_config import loopback_endpoint, session_config

RNG = np.random.default_rng(3)
CAMERA = CameraModel("equidistant", 752, 480, 227.4, 228.0, 376.0, 240.0, (0.01, -0.02, 0.003, 0.0))


def pose(yaw=0.4, t=(1.0, -2.0, 1.5)):
    return RigidTransform.from_yaw(yaw, np.array(t))


def vio_frame(n=50):
    return VioFrame(
        12.25,
        pose(),
        CAMERA,
        np.arange(n) * 7 + 3,
        RNG.uniform(-20, 20, (n, 3)),
        RNG.uniform(0.1, 5, n),
        np.arange(n) % 3 == 0,  # some points held from earlier reports
    )


def odometry():
    cov = np.full((6, 6), np.nan)
    cov[:3, :3] = np.eye(3) * 0.01
    return Odometry(3.5, pose(), np.array([0.5, 0.1, -0.2]), np.array([0.0, 0.01, 0.3]), cov)


def snapshot():
    return MapSnapshot(
        stamp=9.0,
        version=42,
        sphere_centers=RNG.uniform(-5, 5, (10, 3)),
        sphere_radii=RNG.uniform(1, 3, 10),
        edges=np.array([[0, 1], [1, 5], [3, 9]]),
        obstacle_points=RNG.uniform(-5, 5, (100, 3)),
        obstacle_distances=RNG.uniform(0, 5, 100),
        frontiers=RNG.uniform(-5, 5, (4, 3)),
    )


def all_messages():
    return [
        odometry(),
        vio_frame(),
        wire.VioStatus(1.0, TrackingStatus.LOST, "no odometry for 1.2 s"),
        wire.VehicleState(2.0, "EXPLORING", "OFFBOARD", True, 0.72, (1.0, 2.0, 3.0), -0.5, {"drops": 3, "replans": 9}),
        wire.VehiclePose(2.5, pose(1.0), np.array([1.0, 0.0, 0.2])),
        snapshot(),
        wire.PlannedPath(4.0, RNG.uniform(-5, 5, (6, 3))),
        wire.Event(5.0, wire.EventLevel.WARNING, "battery low: returning home ✈"),
    ]


KINDS = {
    Odometry: MessageType.ODOMETRY,
    VioFrame: MessageType.VIO_FRAME,
    wire.VioStatus: MessageType.VIO_STATUS,
    wire.VehicleState: MessageType.STATE,
    wire.VehiclePose: MessageType.POSE,
    MapSnapshot: MessageType.MAP,
    wire.PlannedPath: MessageType.PATH,
    wire.Event: MessageType.EVENT,
}


def assert_same(a, b):
    assert type(a) is type(b)
    assert a.stamp == b.stamp
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, RigidTransform):
            np.testing.assert_allclose(y.rotation, x.rotation, atol=1e-12)
            np.testing.assert_allclose(y.translation, x.translation, atol=1e-12)
        elif isinstance(x, np.ndarray):
            np.testing.assert_allclose(y, x, rtol=1e-6, atol=1e-5)  # point arrays travel as float32
        else:
            assert y == x, name


@pytest.mark.parametrize("msg", all_messages(), ids=lambda m: type(m).__name__)
def test_round_trip(msg):
    data = wire.encode(msg)
    assert data[:4] == wire.MAGIC
    assert_same(msg, wire.decode(KINDS[type(msg)], data))
    assert_same(msg, wire.decode_any(data))


def test_odometry_keeps_unknown_covariance_as_nan():
    out = wire.decode(MessageType.ODOMETRY, wire.encode(odometry()))
    assert np.isnan(out.pose_covariance[3:, 3:]).all()
    assert out.pose_covariance[0, 0] == pytest.approx(0.01)


def test_state_with_unknown_battery_round_trips_as_nan():
    msg = wire.VehicleState(1.0, "IDLE", "POSCTL", False, float("nan"), (0.0, 0.0, 0.0), 0.0)
    out = wire.decode(MessageType.STATE, wire.encode(msg))
    assert np.isnan(out.battery) and out.mission_state == "IDLE" and out.armed is False


def test_map_decimation_caps_obstacle_points():
    m = snapshot()
    out = wire.decode(MessageType.MAP, wire.encode(m, max_obstacle_points=30))
    assert 0 < len(out.obstacle_points) <= 30
    assert len(out.obstacle_distances) == len(out.obstacle_points)
    np.testing.assert_allclose(out.obstacle_points[1], m.obstacle_points[4], rtol=1e-6)
    assert len(out.sphere_radii) == len(m.sphere_radii)


def test_encoder_refuses_over_cap_arrays(monkeypatch):
    monkeypatch.setattr(wire, "MAX_VIO_POINTS", 10)
    with pytest.raises(ValueError, match="cap"):
        wire.encode(vio_frame(11))


def reason_of(kind, data):
    with pytest.raises(WireDecodeError) as e:
        wire.decode(kind, data)
    return e.value.reason


def with_header(data: bytes, **fields) -> bytes:
    magic, version, kind, stamp, length, reserved = struct.unpack_from("<4sHHdII", data)
    values = dict(magic=magic, version=version, kind=kind, stamp=stamp, length=length)
    values.update(fields)
    header = struct.pack("<4sHHdII", *values.values(), reserved)
    return header + data[wire.HEADER_SIZE :]


def frame_bytes_with(positions=None, quality=None, quaternion=None, held=None):
    """A VIO frame's bytes with one field replaced verbatim (bypassing the encoder's float conversions)."""
    data = bytearray(wire.encode(vio_frame(5)))
    body = wire.HEADER_SIZE
    if quaternion is not None:
        data[body : body + 32] = np.asarray(quaternion, "<f8").tobytes()
    points_at = body + 56 + struct.calcsize("<BII9d") + 4 + 5 * 8
    if positions is not None:
        data[points_at : points_at + 60] = np.asarray(positions, "<f4").tobytes()
    if quality is not None:
        data[points_at + 60 : points_at + 80] = np.asarray(quality, "<f4").tobytes()
    if held is not None:
        data[points_at + 80 : points_at + 85] = np.asarray(held, "<u1").tobytes()
    return bytes(data)


def test_malformed_variants_are_rejected_with_their_reason():
    good = wire.encode(vio_frame(5))
    nan_points = np.zeros((5, 3))
    nan_points[2, 1] = np.nan
    cases = {
        "truncated": good[:-1],
        "trailing_bytes": good + b"\0",
        "bad_magic": b"XXXX" + good[4:],
        "wrong_version": with_header(good, version=wire.SCHEMA_VERSION + 1),
        "wrong_type": with_header(good, kind=99),
        "non_finite": frame_bytes_with(positions=nan_points),
        "bad_rotation": frame_bytes_with(quaternion=[0.0, 0.0, 0.0, 2.0]),
    }
    for reason, data in cases.items():
        assert reason_of(MessageType.VIO_FRAME, data) == reason, reason
    assert reason_of(MessageType.VIO_FRAME, frame_bytes_with(quality=[1, 1, np.inf, 1, 1])) == "non_finite"
    assert reason_of(MessageType.VIO_FRAME, frame_bytes_with(held=[0, 1, 2, 0, 0])) == "malformed"
    assert wire.decode(MessageType.VIO_FRAME, frame_bytes_with(held=[0, 1, 1, 0, 0])).held.tolist() == [
        False, True, True, False, False]
    assert reason_of(MessageType.VIO_FRAME, with_header(good, stamp=float("nan"))) == "non_finite"
    assert reason_of(MessageType.VIO_FRAME, good[:10]) == "truncated"
    assert reason_of(MessageType.ODOMETRY, good) == "wrong_type"


def test_cloud_above_cap_is_rejected(monkeypatch):
    data = wire.encode(vio_frame(20))
    monkeypatch.setattr(wire, "MAX_VIO_POINTS", 19)
    assert reason_of(MessageType.VIO_FRAME, data) == "too_large"


def test_nan_pose_and_bad_json_are_rejected():
    data = bytearray(wire.encode(odometry()))
    data[wire.HEADER_SIZE + 32 : wire.HEADER_SIZE + 40] = struct.pack("<d", np.inf)
    assert reason_of(MessageType.ODOMETRY, bytes(data)) == "non_finite"
    body = b"not json"
    bad_state = struct.pack("<4sHHdII", wire.MAGIC, wire.SCHEMA_VERSION, MessageType.STATE, 0.0, 4 + len(body), 0)
    assert reason_of(MessageType.STATE, bad_state + struct.pack("<I", len(body)) + body) == "malformed"
    doc = b'{"mission_state": 1, "flight_mode": "x", "armed": true, "battery": 1, "position": [0,0,0], "yaw": 0,'
    doc += b' "counters": {}}'
    wrong = struct.pack("<4sHHdII", wire.MAGIC, wire.SCHEMA_VERSION, MessageType.STATE, 0.0, 4 + len(doc), 0)
    assert reason_of(MessageType.STATE, wrong + struct.pack("<I", len(doc)) + doc) == "malformed"


def test_map_edges_must_index_spheres():
    m = snapshot()
    bad = MapSnapshot(m.stamp, m.version, m.sphere_centers, m.sphere_radii, np.array([[2, 10]]),
                      m.obstacle_points, m.obstacle_distances, m.frontiers)  # fmt: skip
    assert reason_of(MessageType.MAP, wire.encode(bad)) == "malformed"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400), st.sampled_from(list(MessageType)))
def test_random_bytes_only_raise_wire_decode_error(data, kind):
    with contextlib.suppress(WireDecodeError):
        wire.decode(kind, data)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 10_000), st.integers(0, 255), st.sampled_from(all_messages()))
def test_corrupted_messages_only_raise_wire_decode_error(position, value, msg):
    data = bytearray(wire.encode(msg))
    data[position % len(data)] = value
    with contextlib.suppress(WireDecodeError):
        wire.decode_any(bytes(data))


def test_keys_validate_vehicle_id():
    k = wire.keys("uav-1_b")
    assert k.points == "monospheres/uav-1_b/vio/points"
    assert k.map == "monospheres/uav-1_b/telemetry/map"
    assert k.all == "monospheres/uav-1_b/**"
    for bad in ("", "a/b", "uav*", "a b", "$x"):
        with pytest.raises(ValueError, match="vehicle id"):
            wire.keys(bad)


def test_drop_counter_counts_everything_and_rate_limits_logs(caplog):
    drops = wire.DropCounter(logging.getLogger("test.drops"), log_interval=5.0)
    with caplog.at_level(logging.WARNING, "test.drops"):
        logged = [drops.drop("k", "non_finite", "NaN", now=t) for t in (0.0, 1.0, 2.0, 6.0)]
        drops.drop("k", "truncated", "short", now=2.0)
    assert logged == [True, False, False, True]
    assert drops.counts == {("k", "non_finite"): 4, ("k", "truncated"): 1}
    assert drops.total() == 5 and drops.total("truncated") == 1
    assert len(caplog.records) == 3
    assert "3 dropped since the last report" in caplog.records[1].getMessage()


def test_drop_counter_decode_returns_none_for_garbage():
    drops = wire.DropCounter(logging.getLogger("test.drops"))
    assert drops.decode("k", MessageType.ODOMETRY, b"garbage", now=0.0) is None
    assert drops.counts == {("k", "truncated"): 1}
    assert isinstance(drops.decode("k", MessageType.ODOMETRY, wire.encode(odometry()), now=0.0), Odometry)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_zenoh_round_trip_on_loopback():
    endpoint = loopback_endpoint(free_port())
    keys = wire.keys("wiretest")
    received: list[bytes] = []
    done = threading.Event()

    def on_sample(sample):
        received.append(sample.payload.to_bytes())
        if len(received) == 2:
            done.set()

    with zenoh.open(session_config("peer", listen=[endpoint])) as rx, \
         zenoh.open(session_config("peer", listen=[], connect=[endpoint])) as tx:  # fmt: skip
        rx.declare_subscriber(keys.all, on_sample)
        pub_points, pub_events = tx.declare_publisher(keys.points), tx.declare_publisher(keys.events)
        frame = vio_frame(300)
        event = wire.Event(1.0, wire.EventLevel.INFO, "hello")
        for _ in range(100):  # until the subscription has propagated
            pub_points.put(wire.encode(frame))
            pub_events.put(wire.encode(event))
            if done.wait(0.05):
                break
    assert done.is_set()
    decoded = [wire.decode_any(p) for p in received[:2]]
    frames = [d for d in decoded if isinstance(d, VioFrame)]
    assert frames, decoded
    assert_same(frame, frames[0])
