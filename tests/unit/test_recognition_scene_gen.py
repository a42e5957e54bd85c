"""The synthetic scene generator: ground truth consistent with the rendered points."""

import numpy as np
import trimesh

from posekit.recognition.scene_gen import SceneObject, render_scene, tilted_camera
from posekit.types.cloud import TriangleMesh


def test_scene_ground_truth_and_noise():
    box = trimesh.creation.box([0.1, 0.08, 0.06])
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.03]  # resting on the table
    sc = render_scene([SceneObject("box", TriangleMesh(box.vertices, box.faces), T)], tilted_camera(-15),
                      sigma_z0=0.0, sigma_z2=0.0, table_size=0.5, samples_per_m2=2e6,
                      rng=np.random.default_rng(0))
    assert sc.points.shape == (640 * 480, 3)
    obj = sc.points[sc.labels == 2]
    assert len(obj) > 1000
    Tco = sc.T_camera_object["box"]
    p_obj = (obj - Tco[:3, 3]) @ Tco[:3, :3]
    # noise-free: every object point lies on the box surface
    dist_to_surface = np.min(np.abs(np.abs(p_obj) - [0.05, 0.04, 0.03]), axis=1)
    assert dist_to_surface.max() < 1e-9
    table = sc.points[sc.labels == 1]
    # table points lie on the plane z = 0 of the table frame
    T_table_cam = np.linalg.inv(tilted_camera(-15))
    assert np.abs(table @ T_table_cam[2, :3] + T_table_cam[2, 3]).max() < 1e-9
    noisy = render_scene([SceneObject("box", TriangleMesh(box.vertices, box.faces), T)], tilted_camera(-15),
                         sigma_z0=0.001, sigma_z2=0.0, table_size=0.5, samples_per_m2=2e6,
                         rng=np.random.default_rng(0))
    tn = noisy.points[noisy.labels == 1]
    resid = tn @ T_table_cam[2, :3] + T_table_cam[2, 3]
    assert 0.0003 < resid.std() < 0.002


def test_add_error_and_layout():
    from posekit.recognition.evaluate import add_error, table_layout

    v = np.array([[0.1, 0, 0], [-0.1, 0, 0], [0, 0.1, 0], [0, -0.1, 0]])
    T = np.eye(4)
    T2 = np.eye(4)
    T2[:3, 3] = [0.003, 0.004, 0.0]
    assert abs(add_error(v, T, T2) - 0.005) < 1e-15
    Rz = np.eye(4)
    Rz[:2, :2] = [[0, -1], [1, 0]]  # 90° about z: each vertex moves by 0.1·√2
    assert abs(add_error(v, Rz, T) - 0.1 * np.sqrt(2)) < 1e-12
    box = trimesh.creation.box([0.1, 0.1, 0.1])
    layout = table_layout({f"b{i}": TriangleMesh(box.vertices, box.faces) for i in range(8)})
    xy = np.array([o.T_table_object[:2, 3] for o in layout])
    assert len(layout) == 8 and np.allclose(xy.mean(axis=0), 0)
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(8)
    assert d.min() >= 0.3 - 1e-12
    assert all(abs(o.T_table_object[2, 3] - 0.05) < 1e-12 for o in layout)  # resting on the table


def test_adi_of_symmetric_flip_is_zero():
    from posekit.recognition.evaluate import add_error, adi_error

    box = trimesh.creation.box([0.12, 0.06, 0.04])
    flip = np.diag([-1.0, -1.0, 1.0, 1.0])  # 180° about z: the box maps onto itself
    assert abs(add_error(box.vertices, flip, np.eye(4)) - 2 * np.hypot(0.06, 0.03)) < 1e-12
    assert adi_error(box.vertices, flip, np.eye(4)) < 1e-12
