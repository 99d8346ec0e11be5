"""The recorders' one rotation-matrix-to-quaternion conversion (MuJoCo's mju_mat2Quat) against an
independent reference (scipy's Rotation, equal up to the quaternion's sign), in the order each
recorder needs: Foxglove (w, x, y, z), Rerun (x, y, z, w)."""

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import paci_mujoco as pm
from paci_mujoco.record.foxglove_scene import quaternion_wxyz
from paci_mujoco.record.rerun_log import _quaternion_xyzw


def _same_rotation(q_xyzw, mat):
    mat = np.asarray(mat, dtype=float).reshape(3, 3)
    ref = Rotation.from_matrix(mat).as_quat()  # (x, y, z, w)
    q = np.asarray(q_xyzw)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-12, (q, ref)
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), mat, atol=1e-12)


def _check(mat):
    w, x, y, z = quaternion_wxyz(mat)
    assert w >= 0.0
    _same_rotation((x, y, z, w), mat)
    assert _quaternion_xyzw({"mat": mat}) == [[x, y, z, w]]


def test_random_rotations():
    for m in Rotation.random(500, random_state=7).as_matrix():
        _check(m.tolist())


def test_half_turns_and_axis_permutations():
    mats = [Rotation.from_rotvec(np.pi * a).as_matrix() for a in np.eye(3)]
    mats.append(Rotation.from_rotvec(np.pi * np.array([1.0, 1.0, 0.0]) / np.sqrt(2)).as_matrix())
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.eye(3)[list(perm)] * np.array(signs)[:, None]
            if np.linalg.det(m) > 0:
                mats.append(m)
    for m in mats:
        _check(m.tolist())
    _check(np.eye(3).reshape(9).tolist())  # nine numbers, as MuJoCo's geom_xmat holds them


def test_the_rigs_geoms():
    sim = pm.Simulation(pm.load_scenario("table3_position_mode"), seed=1)
    geoms = [g for b in sim.rig.scene_description()["bodies"].values() for g in b["geoms"]]
    assert geoms
    assert any(not np.allclose(g["mat"], np.eye(3)) for g in geoms)  # a turned one is among them
    for g in geoms:
        _check(g["mat"])


def test_no_matrix_is_the_identity():
    assert _quaternion_xyzw({}) == [[0.0, 0.0, 0.0, 1.0]]
    assert quaternion_wxyz(np.eye(3)) == (1.0, 0.0, 0.0, 0.0)
