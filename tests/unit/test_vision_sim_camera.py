"""The simulated camera: rendered geometry checked by OpenCV's own chessboard detector."""

from __future__ import annotations

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from posekit.vision.calibration import find_chessboard_corners
from posekit.vision.sim_camera import (
    SimCamera,
    SimScene,
    T_world_camera_from_position_yaw,
    TexturedQuad,
    design_experiment_scene,
)

K = np.array([[535.9, 0.0, 320.0], [0.0, 535.9, 240.0], [0.0, 0.0, 1.0]])


def _board_scene(square_px=40):
    cols, rows = 10, 7  # squares -> 9 x 6 inner corners
    tex = np.kron((np.indices((rows, cols)).sum(axis=0) % 2) * 255, np.ones((square_px, square_px))).astype(np.uint8)
    tex = cv2.copyMakeBorder(tex, square_px, square_px, square_px, square_px, cv2.BORDER_CONSTANT, value=255)
    side = 0.05  # metres per square
    W, H = (cols + 2) * side, (rows + 2) * side
    x = 2.0
    corners = np.array([[x, W / 2, 1.0 + H / 2], [x, -W / 2, 1.0 + H / 2], [x, -W / 2, 1.0 - H / 2], [x, W / 2, 1.0 - H / 2]])
    # the quad's corners sit on the centres of the texture's corner pixels, so texture pixel
    # coordinate (u, v) lands at corner0 + u/(w-1) (c1 - c0) + v/(h-1) (c3 - c0); the edge between
    # squares is half a pixel before the first pixel of the next square
    tw, th = tex.shape[1] - 1, tex.shape[0] - 1
    uv = np.array([[(2 + i) * square_px - 0.5, (2 + j) * square_px - 0.5]
                   for j in range(rows - 1) for i in range(cols - 1)], float)
    world = corners[0] + uv[:, :1] / tw * (corners[1] - corners[0]) + uv[:, 1:] / th * (corners[3] - corners[0])
    return SimScene([TexturedQuad(corners, tex, "board")], background=128), world


@pytest.mark.parametrize("dist", [np.zeros(5), np.array([-0.25, 0.08, 0.001, -0.001, 0.0])])
def test_rendered_chessboard_corners_land_where_projection_says(dist):
    scene, world = _board_scene()
    cam = SimCamera(K, dist=dist)
    T = T_world_camera_from_position_yaw([0.6, 0.4, 1.1], -0.25)
    img = scene.render(cam, T)
    found = find_chessboard_corners(img, (9, 6))
    assert found is not None
    expected, depth = cam.project(world, T)
    assert np.all(depth > 0)
    # OpenCV may report the grid in either direction: compare with the better order
    d = min(found - expected, found[::-1] - expected, key=lambda a: np.abs(a).max())
    # measured: no bias (< 0.03 px), 0.28 px mean scatter (the 40 px texture squares are
    # resampled to ~13 px by the bilinear warp, which jitters cornerSubPix), max 0.36 px
    assert np.abs(d.mean(axis=0)).max() < 0.06
    assert np.linalg.norm(d, axis=1).mean() < 0.35 and np.abs(d).max() < 0.6


def test_raycast_inverts_projection_with_distortion(rng):
    cam = SimCamera(K, dist=np.array([-0.1, 0.02, 0.0, 0.0, 0.0]))
    scene = design_experiment_scene(rng)
    T = T_world_camera_from_position_yaw([1.0, 0.2, 0.5], 0.1)
    px = np.column_stack([rng.uniform(0, 640, 300), rng.uniform(0, 480, 300)])
    X, quad = scene.raycast(cam, T, px)
    hit = quad >= 0
    assert hit.mean() > 0.8  # the rest look up at the open ceiling
    assert np.all(px[~hit][:, 1] < 240)
    back, depth = cam.project(X[hit], T)
    np.testing.assert_allclose(back, px[hit], atol=1e-6)
    assert np.all(depth > 0)
    # the box front face is where the scene says (x = 5 m)
    centre, q = scene.raycast(cam, T_world_camera_from_position_yaw([0.0, 0.0, 0.5]), np.array([[320.0, 240.0]]))
    assert scene.quads[q[0]].name == "box"
    np.testing.assert_allclose(centre[0], [5.0, 0.0, 0.5], atol=1e-9)


def test_faces_behind_camera_are_clipped_and_nearest_surface_wins():
    cam = SimCamera(K)
    scene = design_experiment_scene(np.random.default_rng(1))
    img = scene.render(cam, T_world_camera_from_position_yaw([4.6, 0.0, 0.3]))  # 0.4 m from the box
    # the box fills the centre: its texture, not the wall behind it
    _, q = scene.raycast(cam, T_world_camera_from_position_yaw([4.6, 0.0, 0.3]), np.array([[320.0, 240.0]]))
    assert scene.quads[q[0]].name == "box"
    assert img.shape == (480, 640) and img.dtype == np.uint8 and img.std() > 10
