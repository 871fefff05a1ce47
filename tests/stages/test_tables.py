"""Camera tables cached in the dataset: built once, mapped read-only, the same results."""

import dataclasses

import numpy as np

from autolabel.camera import OcamCamera
from autolabel.field.ground import StraightRows, planar_pose
from autolabel.label.project import Projector
from autolabel.label.views import StereoTable
from autolabel.stages.tables import CACHE, cached_projector, cached_stereo_table, camera_key
from autolabel.transform import Rigid, camera_mount

CAMERA = OcamCamera.fit_equidistant(320, 200, 190.0)
MOUNT = camera_mount([0.4, 0.0, 0.9], np.radians([0.0, 22.5, 0.0]))
ROWS = StraightRows(1.25, 0.6, 1, 5.0)


def test_cached_tables_give_the_same_masks_and_tables(tmp_path):
    built = cached_projector(tmp_path, CAMERA, MOUNT.rotation)
    loaded = cached_projector(tmp_path, CAMERA, MOUNT.rotation)
    assert isinstance(loaded._index, np.memmap)  # mapped, not rebuilt
    reference = Projector(CAMERA, MOUNT.rotation)
    for T in (
        planar_pose(0.0, 0.2, 0.1) @ MOUNT,
        Rigid.from_xyz_rpy([0, 0, 0], [0.04, -0.03, 0.2]) @ MOUNT,
    ):
        want = reference.label(T, ROWS).copy()
        np.testing.assert_array_equal(built.label(T, ROWS), want)
        np.testing.assert_array_equal(loaded.label(T, ROWS), want)
    table = cached_stereo_table(tmp_path, CAMERA)
    again = cached_stereo_table(tmp_path, CAMERA)
    fresh = StereoTable(CAMERA)
    for t in (table, again):
        np.testing.assert_array_equal(t.table, fresh.table)
        assert (t.extent, t.size, t.scale) == (fresh.extent, fresh.size, fresh.scale)
    assert len(list((tmp_path / CACHE).iterdir())) == 2


def test_another_camera_or_mount_gets_another_key(tmp_path):
    other = dataclasses.replace(CAMERA, max_incidence=np.radians(80.0))
    assert camera_key(other) != camera_key(CAMERA)
    assert camera_key(CAMERA, MOUNT.rotation) != camera_key(CAMERA, np.eye(3))
    cached_projector(tmp_path, CAMERA, MOUNT.rotation)
    cached_projector(tmp_path, CAMERA, np.eye(3))
    assert len(list((tmp_path / CACHE).iterdir())) == 2


def test_a_damaged_cache_is_rebuilt(tmp_path):
    cached_projector(tmp_path, CAMERA, MOUNT.rotation)
    (folder,) = (tmp_path / CACHE).iterdir()
    (folder / "rx.npy").write_bytes(b"not an array")
    projector = cached_projector(tmp_path, CAMERA, MOUNT.rotation)
    T = planar_pose(0.0, 0.0, 0.0) @ MOUNT
    want = Projector(CAMERA, MOUNT.rotation).label(T, ROWS)
    np.testing.assert_array_equal(projector.label(T, ROWS), want)
