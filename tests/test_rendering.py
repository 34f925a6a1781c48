"""Tests of the Pillow renderer :mod:`multicrowdnav.rendering` on hand-built worlds."""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from multicrowdnav.rendering import (
    COLLIDED_RED,
    FOV_COLOR,
    GOAL_RED,
    HUMAN_SEEN,
    HUMAN_UNSEEN,
    ROBOT_FINISHED_FILL,
    ROBOT_GREEN,
    WHITE,
    RenderSettings,
    render_frame,
    write_video,
)
from multicrowdnav.world import ACTIVE, COLLIDED, REACHED_GOAL, World

# No grid, so that "background" means plain white in the pixel checks.
PLAIN = RenderSettings(grid_spacing=0.0)


def make_world() -> World:
    """2 robots and 3 humans, well apart, all of radius 0.3 m."""
    world = World(n_robots=2, n_humans=3, time_step=0.25)
    world.position[:] = [[-4.0, -4.0], [4.0, -4.0], [-4.0, 4.0], [4.0, 4.0], [0.0, 6.0]]
    world.prev_position[:] = world.position - [[0.2, 0.0], [0.0, 0.2], [0.0, -0.2], [-0.2, 0.0], [0.0, 0.0]]
    world.goal[:] = [[-4.0, 1.0], [7.0, -8.0], [4.0, -4.0], [-4.0, -4.0], [0.0, -6.0]]
    world.radius[:] = 0.3
    world.v_pref[:] = 1.0
    world.heading[:] = [0.0, np.pi / 2, 0.0, 0.0, 0.0]
    world.robot_status[:] = [ACTIVE, ACTIVE]
    return world


SEEN = np.array([False, False, True, False, True])  # human 0 (entity 2) and human 2 (entity 4) are seen


def pixel_of(xy: tuple[float, float], settings: RenderSettings = PLAIN) -> tuple[int, int]:
    """(row, column) of the world point ``xy`` [m]."""
    scale = settings.scale
    col = int(round(0.5 * settings.width + xy[0] * scale))
    row = int(round(0.5 * settings.height - xy[1] * scale))
    return row, col


def render(world: World, **kwargs) -> np.ndarray:
    args = dict(
        seen_by_robots=SEEN,
        predictions=world.predict(5),
        trail=None,
        robot_fov_deg=360.0,
        robot_sensor_range=2.0,
        settings=PLAIN,
    )
    args.update(kwargs)
    return render_frame(world, **args)


def count_color(image: np.ndarray, color: tuple[int, int, int]) -> int:
    return int(np.all(image == np.asarray(color, dtype=np.uint8), axis=-1).sum())


def test_shape_dtype_and_non_trivial() -> None:
    image = render(make_world(), settings=RenderSettings(), title="t = 12.25 s")
    assert image.shape == (640, 640, 3)
    assert image.dtype == np.uint8
    assert not np.all(image == 255)
    n_colors = len(np.unique(image.reshape(-1, 3), axis=0))
    assert n_colors > 20


def test_non_square_image() -> None:
    settings = RenderSettings(width=800, height=400, extent=5.0)
    image = render(make_world(), settings=settings)
    assert image.shape == (400, 800, 3)


def test_entity_colors() -> None:
    world = make_world()
    image = render(world)
    for i in range(world.n_robots):
        assert tuple(image[pixel_of(world.position[i])]) == ROBOT_GREEN
    assert tuple(image[pixel_of(world.position[2])]) == HUMAN_SEEN
    assert tuple(image[pixel_of(world.position[3])]) == HUMAN_UNSEEN
    assert tuple(image[pixel_of(world.position[4])]) == HUMAN_SEEN


def test_goal_star_is_red() -> None:
    world = make_world()
    image = render(world)
    assert tuple(image[pixel_of(world.goal[0])]) == GOAL_RED
    # goals of humans are not drawn
    assert tuple(image[pixel_of(world.goal[4])]) == WHITE


def test_goal_line_is_dashed_blue() -> None:
    world = make_world()
    image = render(world, robot_sensor_range=0.0)
    # robot 0 goes straight up from (-4, -4) to (-4, 1): sample the column between them
    top, col = pixel_of((-4.0, 0.0))
    bottom, _ = pixel_of((-4.0, -3.0))
    column = image[top:bottom, col - 1 : col + 2]
    blue = (column[..., 2] > 150) & (column[..., 0] < 100)
    rows_blue = blue.any(axis=1)
    assert 0.2 < rows_blue.mean() < 0.9  # present, with gaps


def test_finished_robots() -> None:
    world = make_world()
    world.robot_status[:] = [REACHED_GOAL, COLLIDED]
    image = render(world)
    assert tuple(image[pixel_of(world.position[0])]) == ROBOT_FINISHED_FILL
    assert tuple(image[pixel_of(world.position[1])]) == ROBOT_FINISHED_FILL
    row, col = pixel_of(world.position[1])
    box = image[row - 12 : row + 13, col - 12 : col + 13]
    assert count_color(box, COLLIDED_RED) > 20
    # no field of view drawn for finished robots
    assert count_color(image, FOV_COLOR) == 0


def test_field_of_view_circle_and_sector() -> None:
    world = make_world()
    full = render(world, robot_fov_deg=360.0)
    sector = render(world, robot_fov_deg=90.0)
    n_full, n_sector = count_color(full, FOV_COLOR), count_color(sector, FOV_COLOR)
    assert n_full > 0 and n_sector > 0
    assert n_sector < n_full
    # robot 0 looks along +x: the sector covers (-4 + 2.3, -4) but not (-4 - 2.3, -4)
    ahead_row, ahead_col = pixel_of((-4.0 + 2.3, -4.0))
    behind_row, behind_col = pixel_of((-4.0 - 2.3, -4.0))
    behind = sector[behind_row - 6 : behind_row + 7, behind_col - 6 : behind_col + 7]
    assert count_color(behind, FOV_COLOR) == 0
    # dashes: the full circle passes both points
    for row, col in ((ahead_row, ahead_col), (behind_row, behind_col)):
        assert count_color(full[row - 8 : row + 9, col - 8 : col + 9], FOV_COLOR) > 0


def test_predictions_only_for_seen_humans() -> None:
    world = make_world()
    predictions = world.position[:, None, :] + np.array([0.0, -1.5])  # one prediction 1.5 m below each
    with_pred = render(world, predictions=predictions[:, :1])
    without = render(world, predictions=None)
    diff = np.any(with_pred != without, axis=-1)

    def changed_near(xy: tuple[float, float]) -> int:
        row, col = pixel_of(xy)
        return int(diff[row - 12 : row + 13, col - 12 : col + 13].sum())

    assert changed_near(tuple(predictions[0, 0])) > 0  # robot
    assert changed_near(tuple(predictions[2, 0])) > 0  # seen human
    assert changed_near(tuple(predictions[3, 0])) == 0  # unseen human


def test_trail_fades_and_skips_teleports() -> None:
    world = make_world()
    steps = np.arange(10, 0, -1)[:, None] * 0.2  # 10 past steps, oldest first, 0.2 m apart
    trail = np.repeat(world.position[None], 10, axis=0)
    trail[:, 2, 0] = world.position[2, 0] - steps[:, 0]  # human 0 walked in from the left
    trail[:5, 3] = [9.0, -9.0]  # human 1 was far away and teleported 5 steps ago
    image = render(world, trail=trail, predictions=None)
    row, _ = pixel_of(world.position[2])
    _, old_col = pixel_of((world.position[2, 0] - 1.9, 0.0))
    _, new_col = pixel_of((world.position[2, 0] - 0.6, 0.0))
    old, new = image[row, old_col].astype(int), image[row, new_col].astype(int)
    assert tuple(old) != WHITE and tuple(new) != WHITE
    assert old.sum() > new.sum()  # older parts are closer to white
    # no line across the jump of human 1
    mid = 0.5 * (np.array([9.0, -9.0]) + world.position[3])
    assert tuple(image[pixel_of(tuple(mid))]) == WHITE


def test_trail_length_zero_and_nan_positions() -> None:
    world = make_world()
    trail = np.repeat(world.position[None], 3, axis=0) - 0.3
    no_trail = render(world, trail=None)
    assert np.array_equal(
        render(world, trail=trail, settings=RenderSettings(grid_spacing=0.0, trail_length=0)), no_trail
    )
    world.position[3] = np.nan
    world.heading[0] = np.nan
    world.goal[1] = [1e12, -1e12]  # far outside the view: the goal line is clipped
    image = render(world, trail=trail)
    assert image.shape == (640, 640, 3)


def test_robots_only_world() -> None:
    world = World(n_robots=3, n_humans=0, time_step=0.25)
    world.position[:] = [[0.0, 0.0], [2.0, 0.0], [50.0, 50.0]]  # the last one is outside the view
    world.radius[:] = 0.3
    world.goal[:] = [[0.0, 5.0], [2.0, -5.0], [60.0, 60.0]]
    image = render_frame(
        world,
        seen_by_robots=np.zeros(3, dtype=bool),
        predictions=None,
        trail=None,
        robot_fov_deg=360.0,
        robot_sensor_range=5.0,
    )
    assert tuple(image[pixel_of((0.0, 0.0), RenderSettings())]) == ROBOT_GREEN


def test_render_150_frames_is_fast() -> None:
    rng = np.random.default_rng(0)
    world = World(n_robots=5, n_humans=20, time_step=0.25)
    world.position[:] = rng.uniform(-8.0, 8.0, (25, 2))
    world.goal[:] = rng.uniform(-8.0, 8.0, (25, 2))
    world.radius[:] = 0.3
    world.v_pref[:] = 1.0
    history = []
    start = time.perf_counter()
    for _ in range(150):
        history.append(world.position.copy())
        world.prev_position = world.position.copy()
        world.position = world.position + rng.uniform(-0.2, 0.2, (25, 2))
        render_frame(
            world,
            seen_by_robots=rng.random(25) < 0.5,
            predictions=world.predict(5),
            trail=np.asarray(history[-20:]),
            robot_fov_deg=360.0,
            robot_sensor_range=5.0,
            title=f"t = {world.time:.2f} s",
        )
    elapsed = time.perf_counter() - start
    print(f"150 frames: {elapsed:.2f} s ({elapsed / 150 * 1e3:.1f} ms/frame)")
    assert elapsed < 30.0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"width": 0}, "width"),
        ({"height": 10**6}, "height"),
        ({"width": 64.5}, "width"),
        ({"extent": 0.0}, "extent"),
        ({"extent": float("nan")}, "extent"),
        ({"trail_length": -1}, "trail_length"),
        ({"grid_spacing": -1.0}, "grid_spacing"),
    ],
)
def test_bad_settings(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        RenderSettings(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"robot_fov_deg": 0.0}, "robot_fov_deg"),
        ({"robot_fov_deg": 400.0}, "robot_fov_deg"),
        ({"robot_sensor_range": -1.0}, "robot_sensor_range"),
        ({"seen_by_robots": np.ones(4, dtype=bool)}, "seen_by_robots"),
        ({"predictions": np.zeros((5, 3))}, "predictions"),
        ({"trail": np.zeros((3, 4, 2))}, "trail"),
    ],
)
def test_bad_render_arguments(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        render(make_world(), **kwargs)


def frames_for_video(n: int) -> list[np.ndarray]:
    world = make_world()
    frames = []
    for k in range(n):
        world.position[0, 0] = -4.0 + 0.5 * k
        frames.append(render(world, settings=RenderSettings(width=160, height=120), title=f"{k}"))
    return frames


def test_write_gif(tmp_path: Path) -> None:
    frames = frames_for_video(6)
    out = write_video(frames, tmp_path / "episode.gif", fps=4.0)
    assert out == tmp_path / "episode.gif"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.gif"]  # no temporary file left
    with Image.open(out) as gif:
        assert gif.format == "GIF"
        assert gif.n_frames == 6
        assert gif.size == (160, 120)
        assert gif.info.get("loop") == 0
        assert gif.info.get("duration") == 250
        gif.seek(3)
        first = np.asarray(gif.convert("RGB"))
    assert first.shape == (120, 160, 3)


def test_videos_follow_the_umask_like_every_other_output(tmp_path: Path) -> None:
    import os

    previous = os.umask(0o022)
    try:
        out = write_video(frames_for_video(2), tmp_path / "episode.gif")
        (tmp_path / "other.txt").write_text("x")
    finally:
        os.umask(previous)
    assert out.stat().st_mode & 0o777 == (tmp_path / "other.txt").stat().st_mode & 0o777 == 0o644


def test_write_gif_overwrites_atomically(tmp_path: Path) -> None:
    path = tmp_path / "a.gif"
    write_video(frames_for_video(2), path)
    write_video(frames_for_video(3), str(path))
    with Image.open(path) as gif:
        assert gif.n_frames == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif"]


def test_write_mp4(tmp_path: Path) -> None:
    path = tmp_path / "episode.mp4"
    if importlib.util.find_spec("imageio_ffmpeg") is None:
        with pytest.raises(RuntimeError, match="imageio-ffmpeg"):
            write_video(frames_for_video(3), path)
        assert not any(tmp_path.iterdir())
    else:
        write_video(frames_for_video(3), path)
        assert path.stat().st_size > 0
        assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.mp4"]


def test_write_video_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"episode\.avi.*\.gif"):
        write_video(frames_for_video(1), tmp_path / "episode.avi")
    with pytest.raises(ValueError, match="empty"):
        write_video([], tmp_path / "episode.gif")
    with pytest.raises(ValueError, match="fps"):
        write_video(frames_for_video(1), tmp_path / "episode.gif", fps=0.0)
    with pytest.raises(ValueError, match=r"frames\[1\]"):
        write_video([np.zeros((8, 8, 3), np.uint8), np.zeros((8, 9, 3), np.uint8)], tmp_path / "x.gif")
    assert not any(tmp_path.iterdir())


def test_env_frames_have_a_legend_unless_turned_off() -> None:
    import multicrowdnav

    env = multicrowdnav.parallel_env("R2H3", render_mode="rgb_array")
    env.reset(seed=0)
    with_legend = env.render()
    env.engine.legend = False
    without = env.render()
    corner = (slice(with_legend.shape[0] - 200, None), slice(0, 260))
    assert not np.array_equal(with_legend[corner], without[corner])
    outside = (slice(0, with_legend.shape[0] - 220), slice(None))
    assert np.array_equal(with_legend[outside], without[outside])  # the legend draws only in its corner
