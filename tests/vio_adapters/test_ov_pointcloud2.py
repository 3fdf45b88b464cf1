import numpy as np
import pytest

from vio_adapters.openvins_assembler import CLOUD_TYPE, deserialize_cdr
from vio_adapters.openvins_messages import cloud_message, to_cdr
from vio_adapters.pointcloud2 import PointCloudError, read_points

XYZ = np.random.default_rng(1).uniform(-10, 10, (12, 3))


def through_cdr(msg):
    return deserialize_cdr(to_cdr(msg), CLOUD_TYPE)


@pytest.mark.parametrize(
    "layout",
    [
        dict(),
        dict(dtype="f8"),
        dict(big_endian=True),
        dict(big_endian=True, dtype="f8"),
        dict(leading_padding=5, extra={"intensity": np.arange(12, dtype="<f4"), "ring": np.arange(12, dtype="<u2")}),
        dict(row_padding=7, height=3),
        dict(row_padding=3, height=4, big_endian=True, dtype="f8", leading_padding=2),
    ],
    ids=["f4", "f8", "f4-be", "f8-be", "extra-fields", "row-padding", "everything"],
)
def test_xyz_in_any_layout(layout):
    points = read_points(through_cdr(cloud_message(1.0, XYZ, **layout)))
    atol = 1e-12 if layout.get("dtype") == "f8" else 1e-5
    np.testing.assert_allclose(points.xyz, XYZ, atol=atol)
    assert points.ids is None and points.variance is None


def test_id_and_variance_fields_are_read_in_big_endian():
    extra = {"id": np.arange(100, 112, dtype=">u4"), "covariance": np.linspace(0.01, 0.12, 12).astype(">f8")}
    points = read_points(through_cdr(cloud_message(1.0, XYZ, big_endian=True, extra=extra)))
    np.testing.assert_array_equal(points.ids, np.arange(100, 112))
    np.testing.assert_allclose(points.variance, np.linspace(0.01, 0.12, 12))


def test_empty_cloud_has_no_points():
    points = read_points(through_cdr(cloud_message(1.0, np.zeros((0, 3)))))
    assert points.xyz.shape == (0, 3)


def reason(msg):
    with pytest.raises(PointCloudError) as e:
        read_points(msg)
    return e.value.reason


def test_inconsistent_layouts_are_rejected():
    msg = cloud_message(1.0, XYZ)
    msg.fields = [f for f in msg.fields if f.name != "z"]
    assert reason(msg) == "missing_field"
    msg = cloud_message(1.0, XYZ)
    msg.fields[0].datatype = 5  # int32 x
    assert reason(msg) == "bad_field"
    msg = cloud_message(1.0, XYZ)
    msg.fields[2].offset = 10  # z past point_step 12
    assert reason(msg) == "bad_layout"
    msg = cloud_message(1.0, XYZ)
    msg.data = msg.data[:-1]
    assert reason(msg) == "truncated"
    msg = cloud_message(1.0, XYZ)
    msg.row_step = 4
    assert reason(msg) == "bad_layout"
