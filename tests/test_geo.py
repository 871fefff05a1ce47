"""LocalFrame: WGS84 <-> ENU / projected CRS, and headings corrected for grid convergence."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod, Proj

from autolabel.errors import GeoError
from autolabel.geo import LocalFrame
from autolabel.transform import wrap_angle

GEOD = Geod(ellps="WGS84")
ENU = LocalFrame.enu(59.66, 10.77, 95.0)
UTM = LocalFrame.projected("EPSG:25832")

offsets = st.tuples(
    st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(-50, 50)
)  # metres around the datum: a field and then some


@settings(max_examples=60, deadline=None)
@given(offsets)
def test_enu_round_trip_within_a_millimetre(d):
    llh = ENU.to_wgs84(np.array([d]))
    back = ENU.to_local(llh[:, 0], llh[:, 1], llh[:, 2])
    assert np.max(np.abs(back - np.array([d]))) < 1e-3


@settings(max_examples=60, deadline=None)
@given(st.floats(54.0, 64.0), st.floats(6.0, 12.0), st.floats(-10.0, 500.0))
def test_utm_round_trip_within_a_millimetre(lat, lon, alt):
    xyz = UTM.to_local(lat, lon, alt)
    llh = UTM.to_wgs84(xyz)
    back = UTM.to_local(llh[:, 0], llh[:, 1], llh[:, 2])
    assert np.max(np.abs(back - xyz)) < 1e-3
    assert llh[0, 2] == pytest.approx(alt, abs=1e-6)


def test_enu_axes_point_east_north_up():
    """A geodesic step of 10 m due east (north) lands on local x (y); the datum is the origin.

    The datum is on the ellipsoid (h = 0): at height h the same step would be longer by h / R.
    """
    assert np.allclose(ENU.to_local(*ENU.datum), 0, atol=1e-9)
    frame = LocalFrame.enu(59.66, 10.77, 0.0)
    lat, lon, alt = frame.datum
    lon_e, lat_e, _ = GEOD.fwd(lon, lat, 90.0, 10.0)
    lon_n, lat_n, _ = GEOD.fwd(lon, lat, 0.0, 10.0)
    east = frame.to_local(lat_e, lon_e, alt)[0]
    north = frame.to_local(lat_n, lon_n, alt)[0]
    assert east[0] == pytest.approx(10.0, abs=1e-4)
    assert abs(east[1]) < 1e-4
    assert north[1] == pytest.approx(10.0, abs=1e-4)
    assert abs(north[0]) < 1e-4
    assert east[2] == pytest.approx(-(10.0**2) / (2 * 6.36e6), abs=2e-6)  # the Earth curves away


@pytest.mark.parametrize(
    ("lat", "lon"), [(59.66, 10.77), (59.66, 7.0), (48.0, 11.9), (-33.0, 10.0)]
)
def test_grid_convergence_matches_pyproj(lat, lon):
    """True north in UTM grid coordinates is rotated by pyproj's meridian convergence.

    East of the central meridian (9 deg E in zone 32) in the north, meridians lean towards the
    pole, so true north points west of grid north: a counter-clockwise (positive yaw) turn by
    the convergence angle, which pyproj reports positive there.
    """
    gamma = Proj("EPSG:25832").get_factors(lon, lat).meridian_convergence
    north = UTM.local_yaw(lat, lon, math.pi / 2)[0]
    assert math.degrees(north) == pytest.approx(90.0 + gamma, abs=1e-6)
    east = UTM.local_yaw(lat, lon, 0.0)[0]
    assert math.degrees(east) == pytest.approx(gamma, abs=1e-4)  # conformal: angles kept
    if lon > 9 and lat > 0:
        assert gamma > 1.0  # about 1.5 deg at 60 N, the example


def test_enu_yaw_is_unchanged_at_the_datum():
    lat, lon, _ = ENU.datum
    yaw = np.array([-3.0, -1.0, 0.0, 0.5, 2.0])
    assert np.allclose(ENU.local_yaw(lat, lon, yaw), yaw, atol=1e-7)


def test_to_dict_round_trip_and_errors():
    for frame in (ENU, UTM):
        assert LocalFrame.from_dict(frame.to_dict()) == frame
    with pytest.raises(GeoError, match="unknown CRS 'EPSG:0'"):
        LocalFrame.projected("EPSG:0")
    with pytest.raises(GeoError, match="is not projected"):
        LocalFrame.projected("EPSG:4326")
    with pytest.raises(GeoError, match="not a valid WGS84 position"):
        LocalFrame.enu(95.0, 10.0)
    with pytest.raises(GeoError, match="unknown local frame description"):
        LocalFrame.from_dict({"kind": "polar"})


def test_wrap_angle():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert np.allclose(wrap_angle([0.1, 2 * math.pi + 0.1]), [0.1, 0.1])
