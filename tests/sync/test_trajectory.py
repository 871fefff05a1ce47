"""Trajectory.pose_at: exact at samples, linear between, shortest arc, gaps, lever arm."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autolabel.errors import SyncError
from autolabel.sync.trajectory import Trajectory, course_over_ground, rotate_rpy, sort_unique
from autolabel.transform import rpy_to_matrix

S = 1_000_000_000


def _traj(fix_t, xyz, head_t=None, yaw=None, **kw):
    head_t = fix_t if head_t is None else head_t
    yaw = np.zeros(len(head_t)) if yaw is None else yaw
    return Trajectory(np.asarray(fix_t), np.asarray(xyz, float), np.asarray(head_t), yaw, **kw)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.integers(1, 10**8), min_size=2, max_size=30),
    st.integers(0, 2**32),
)
def test_pose_is_exact_at_sample_stamps(steps, seed):
    rng = np.random.default_rng(seed)
    t = 10**18 + np.cumsum(steps)
    xyz = rng.normal(0, 100, (t.size, 3))
    yaw = rng.uniform(-math.pi, math.pi, t.size)
    traj = _traj(t, xyz, t, yaw, max_gap=1e9, max_heading_gap=1e9)
    p = traj.pose_at(t)
    assert p.valid.all()
    np.testing.assert_array_equal(p.xyz, xyz)
    np.testing.assert_allclose(p.yaw, yaw, atol=1e-12)
    assert not p.gap_s.any()


def test_positions_are_linear_between_fixes():
    traj = _traj([0, 2 * S], [[0, 0, 0], [2, 4, -6]], max_gap=2.0, max_heading_gap=2.0)
    p = traj.pose_at([S // 2, S, 3 * S // 2])
    np.testing.assert_allclose(p.xyz, [[0.5, 1, -1.5], [1, 2, -3], [1.5, 3, -4.5]])
    np.testing.assert_allclose(p.gap_s, [1.5, 1.0, 1.5])


def test_angles_take_the_shortest_arc():
    yaw = np.radians([179.0, -179.0])
    traj = _traj([0, S], [[0, 0, 0], [1, 0, 0]], yaw=yaw, max_gap=1.0)
    p = traj.pose_at([S // 2, S // 4])
    assert math.degrees(abs(p.yaw[0])) == pytest.approx(180.0)
    assert math.degrees(p.yaw[1]) == pytest.approx(179.5)


def test_outside_coverage_and_gaps_are_dropped_with_reasons():
    """A frame farther than max_gap from the fix on either side is dropped: in a hole of
    0.6 s between fixes, only frames within 0.25 s of both neighbours could be kept (none)."""
    t = np.array([10, 11, 12, 18, 19]) * S // 10
    traj = _traj(
        t, np.zeros((5, 3)), head_t=np.array([9, 20]) * S // 10, max_gap=0.25,
        max_heading_gap=2.0,
    )  # fmt: skip
    stamps = np.array([5, 10, 11.5, 13.5, 15, 17, 19, 21]) * S / 10
    p = traj.pose_at(stamps.astype(np.int64))
    assert p.reason.tolist() == [
        "outside_gnss", "", "", "fix_gap", "fix_gap", "fix_gap", "", "outside_gnss",
    ]  # fmt: skip
    np.testing.assert_allclose(p.gap_s[1:7], [0.0, 0.05, 0.45, 0.3, 0.5, 0.0])
    assert np.isnan(p.xyz[~p.valid]).all()
    assert np.isnan(p.yaw[~p.valid]).all()
    headings = _traj([0, 10 * S], np.zeros((2, 3)), head_t=[0, 2 * S, 9 * S], max_gap=10.0)
    q = headings.pose_at([S, 5 * S, 9 * S + 1])
    assert q.reason.tolist() == ["", "heading_gap", "outside_heading"]


def test_lever_arm_is_rotated_by_the_attitude():
    """base = antenna - R(roll, pitch, yaw) @ lever, R from transform.rpy_to_matrix."""
    lever = np.array([0.5, -0.2, 1.2])
    roll, pitch, yaw = 0.05, 0.1, 2.0
    antenna = np.array([[10.0, 20.0, 3.0], [10.0, 20.0, 3.0]])
    traj = _traj(
        [0, S], antenna, yaw=np.full(2, yaw), pitch=np.full(2, pitch), roll=np.full(2, roll),
        lever_arm=lever, max_gap=1.0,
    )  # fmt: skip
    p = traj.pose_at([S // 2])
    expected = antenna[0] - rpy_to_matrix(roll, pitch, yaw) @ lever
    np.testing.assert_allclose(p.xyz[0], expected, atol=1e-12)
    # a mast 1.2 m high, nose down 0.1 rad, facing north: the antenna is 0.12 m ahead
    mast = _traj(
        [0, S], antenna, yaw=np.full(2, math.pi / 2), pitch=np.full(2, 0.1),
        lever_arm=[0, 0, 1.2],
    )  # fmt: skip
    base = mast.pose_at([0]).xyz[0]
    assert base[1] == pytest.approx(20.0 - 1.2 * math.sin(0.1))
    assert base[0] == pytest.approx(10.0)


def test_unmeasured_roll_pitch_are_nan_and_level_for_the_lever_arm():
    traj = _traj([0, S], [[0, 0, 1.2], [0, 0, 1.2]], yaw=np.zeros(2), lever_arm=[0, 0, 1.2])
    p = traj.pose_at([0])
    assert np.isnan(p.roll[0])
    assert np.isnan(p.pitch[0])
    np.testing.assert_allclose(p.xyz[0], [0, 0, 0])


@settings(max_examples=50, deadline=None)
@given(st.floats(-3, 3), st.floats(-1.5, 1.5), st.floats(-3.2, 3.2))
def test_rotate_rpy_matches_the_matrix(roll, pitch, yaw):
    v = np.array([0.3, -1.1, 2.0])
    got = rotate_rpy(np.array([roll]), np.array([pitch]), np.array([yaw]), v)[0]
    np.testing.assert_allclose(got, rpy_to_matrix(roll, pitch, yaw) @ v, atol=1e-12)


def test_fix_status_and_std_are_the_worse_of_the_two_fixes():
    traj = _traj(
        [0, S, 2 * S], np.zeros((3, 3)), fix_status=[2, 1, 2], horizontal_std=[0.01, 0.05, 0.02],
        max_gap=1.0,
    )  # fmt: skip
    p = traj.pose_at([S // 2, 3 * S // 2, 0])
    assert p.fix_status.tolist() == [1, 1, 2]
    np.testing.assert_allclose(p.horizontal_std, [0.05, 0.05, 0.01])  # on a fix: its own


def test_course_over_ground():
    t = np.arange(6) * S // 10
    east = np.column_stack([np.arange(6) * 0.1, np.zeros(6), np.zeros(6)])  # 1 m/s east
    stamps, yaw = course_over_ground(t, east)
    np.testing.assert_array_equal(stamps, t[:-1] + S // 20)
    np.testing.assert_allclose(yaw, 0.0)
    north_west = east[:, [0, 0, 2]] * [-1, 1, 0]
    assert course_over_ground(t, north_west)[1] == pytest.approx(np.full(5, 3 * math.pi / 4))
    still = np.zeros((6, 3)) + np.arange(6)[:, None] * 0.001  # 1.4 cm/s: not moving
    assert course_over_ground(t, still)[0].size == 0


def test_sort_unique_and_construction_errors():
    order, dups = sort_unique([5, 3, 5, 1])
    assert order.tolist() == [3, 1, 0]
    assert dups == 1
    with pytest.raises(SyncError, match="1 usable GNSS fix"):
        _traj([0], [[0, 0, 0]])
    with pytest.raises(SyncError, match="no usable heading samples"):
        _traj([0, S], np.zeros((2, 3)), head_t=[], yaw=np.zeros(0))
    with pytest.raises(ValueError, match="strictly increasing"):
        _traj([S, 0], np.zeros((2, 3)))


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("antenna", np.nan),
        ("antenna", np.inf),
        ("yaw", np.nan),
        ("pitch", np.inf),
        ("roll", -np.inf),
    ],
)
def test_non_finite_samples_are_refused(field, value):
    xyz = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.1], [2.0, 1.0, 0.2]])
    yaw, pitch, roll = np.zeros(3), np.zeros(3), np.zeros(3)
    target = {"antenna": xyz[1], "yaw": yaw[1:2], "pitch": pitch[1:2], "roll": roll[1:2]}[field]
    target[0] = value
    with pytest.raises(SyncError, match=r"of sample 1 is not finite"):
        Trajectory([0, 10, 20], xyz, [0, 10, 20], yaw, pitch, roll)


def test_unmeasured_pitch_and_roll_stay_allowed():
    xyz = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.1]])
    poses = Trajectory([0, 10], xyz, [0, 10], [0.1, 0.2]).pose_at([5])
    assert np.allclose(poses.xyz, [[0.5, 0.25, 0.05]])
    assert np.isnan(poses.pitch).all()
    assert poses.reason.tolist() == [""]


def test_a_batch_of_stamps_gives_each_stamp_s_own_pose_bit_for_bit():
    """The extract places a block of frames in one call; each row must be the one-stamp call's.

    Non-zero roll, pitch and yaw (a lever arm that all three move), stamps between samples, on
    fixes and headings, at both ends, outside, in a fix gap and a heading gap, and repeated.
    """
    rng = np.random.default_rng(15)
    fix_t = 10**18 + np.cumsum(rng.integers(S // 20, S // 5, 300))
    fix_t[150:] += 2 * S  # a fix gap
    head_t = fix_t[0] + S // 7 + np.cumsum(rng.integers(S // 20, S // 4, 250))
    head_t[100:] += 3 * S  # a heading gap
    traj = Trajectory(
        fix_t, np.cumsum(rng.normal(0, 0.3, (300, 3)), axis=0) + np.array([4e5, 5e6, 80]), head_t,
        rng.uniform(-math.pi, math.pi, 250), rng.uniform(-0.2, 0.2, 250),
        rng.uniform(-0.2, 0.2, 250), lever_arm=(0.4, -0.3, 1.6),
        fix_status=rng.integers(0, 3, 300), horizontal_std=rng.uniform(0.01, 0.5, 300),
        max_gap=0.5, max_heading_gap=0.6,
    )  # fmt: skip
    between = rng.integers(fix_t[0] - S, fix_t[-1] + S, 2000)
    stamps = np.concatenate([between, fix_t[::7], head_t[::5], [fix_t[0], fix_t[-1]], between[:9]])
    batch = traj.pose_at(stamps)
    assert set(batch.reason.tolist()) == {"", "outside_gnss", "fix_gap", "outside_heading",
                                          "heading_gap"}  # fmt: skip
    assert (np.abs(batch.roll[batch.valid]) > 1e-3).mean() > 0.9
    for i, t in enumerate(stamps.tolist()):
        one = traj.pose_at([t])
        for name, column in zip(batch._fields, batch, strict=True):
            assert column[i].tobytes() == getattr(one, name)[0].tobytes(), (name, i)
