import mujoco
import numpy as np
import pytest
from PIL import Image

from bricklax.sim import cell, model, video

CLAY = np.array([0.7, 0.33, 0.22])


@pytest.fixture(scope="module")
def cell_scene():
    m = model.load_model()
    ids = model.scene_ids(m)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, ids.home_key)
    d.mocap_pos[ids.wall_mocap] = [0.0, 6.0, -2.0]  # every wall brick out of sight
    brick = np.array([1.0, 0.1, 0.4])
    d.qpos[ids.brick_held_qpos : ids.brick_held_qpos + 7] = [*brick, 1, 0, 0, 0]
    mujoco.mj_forward(m, d)
    return m, ids, d, brick, video.video_scene(m)


def _hue(pixel):
    rgb = np.asarray(pixel, float)
    return rgb / rgb.sum()


def test_cell_view_is_the_mjcf_camera(cell_scene):
    m, ids, d, _, _ = cell_scene
    eye, rot = video.VIEWS["cell"].pose()
    np.testing.assert_allclose(eye, d.cam_xpos[ids.camera], atol=1e-9)
    np.testing.assert_allclose(rot, d.cam_xmat[ids.camera].reshape(3, 3), atol=1e-9)
    assert video.VIEWS["cell"].fovy_deg == pytest.approx(m.cam_fovy[ids.camera])


@pytest.mark.parametrize("name", ["cell", "oblique"])
def test_brick_in_view_shows_its_colour(cell_scene, name):
    _, _, d, brick, scene = cell_scene
    view = video.get_view(name, 48)
    img = np.asarray(video.frame(scene, d.geom_xpos, d.geom_xmat, view))
    assert img.shape == (48, view.width, 3) and img.dtype == np.uint8
    row, col = video.View.project(view, brick + [0, 0, cell.BRICK_HALF[2]]).astype(int)
    assert 0 <= row < img.shape[0] and 0 <= col < img.shape[1]
    np.testing.assert_allclose(_hue(img[row, col]), CLAY / CLAY.sum(), atol=0.02)
    assert img[row, col].max() > 60  # lit, not the unlit black of a miss


def test_sky_and_floor(cell_scene):
    _, _, d, _, scene = cell_scene
    up = video.View(eye=(5.0, 5.0, 1.0), target=(6.0, 6.0, 5.0), height=8, width=8)
    sky = np.asarray(video.frame(scene, d.geom_xpos, d.geom_xmat, up))
    assert np.all(sky == sky[0, 0]) and sky[0, 0, 2] > sky[0, 0, 0]  # one bluish colour
    down = video.View(
        eye=(3.0, 3.0, 1.5),
        target=(3.0, 3.0, 0.0),
        up=(0.0, 1.0, 0.0),
        fovy_deg=90.0,
        height=16,
        width=16,
    )
    floor = np.asarray(video.frame(scene, d.geom_xpos, d.geom_xmat, down)).astype(float)
    assert np.ptp(floor[..., 0] - floor[..., 2]) < 3  # grey everywhere
    assert len(np.unique(floor[..., 0])) == 2  # two checker tiles in a 3 m wide patch


def test_view_validation():
    with pytest.raises(ValueError, match="parallel"):
        video.View(eye=(0, 0, 2), target=(0, 0, 0))
    with pytest.raises(ValueError, match="unknown view"):
        video.get_view("nope")
    assert video.get_view("oblique", 60).width == 80


def _frames(n=5, h=12, w=20):
    rng = np.random.default_rng(0)
    return [rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for _ in range(n)]


def test_gif_round_trip(tmp_path):
    path = video.write_video(_frames(), tmp_path / "a.gif", fps=10)
    with Image.open(path) as im:
        assert im.n_frames == 5 and im.size == (20, 12)
        assert im.info["duration"] == 100


def test_strip_and_png_folder(tmp_path):
    strip = video.write_video(_frames(5), tmp_path / "s.png", ncols=2)
    with Image.open(strip) as im:
        assert im.size == (2 * 20, 3 * 12)
    np.testing.assert_array_equal(np.asarray(Image.open(strip))[12:24, 20:40], _frames(5)[3])
    folder = video.write_video(_frames(3), tmp_path / "pngs")
    assert sorted(p.name for p in folder.iterdir()) == [f"frame_0000{i}.png" for i in range(3)]


def test_writer_errors(tmp_path):
    with pytest.raises(ValueError, match="format"):
        video.write_video(_frames(), tmp_path / "a.avi")
    with pytest.raises(ValueError, match="no frames"):
        video.write_gif([], tmp_path / "a.gif")
    if not video.mp4_available():
        with pytest.raises(RuntimeError, match="imageio"):
            video.write_video(_frames(), tmp_path / "a.mp4")
