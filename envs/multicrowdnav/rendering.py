"""Fast, stateless Pillow renderer of a MultiCrowdNav :class:`~multicrowdnav.world.World`.

:func:`render_frame` turns one world state into an ``(height, width, 3)`` uint8 RGB image in the style of
the MultiSoc paper's simulator figure: white background with a light grid, robots as green discs with
their index, each active robot's field of view as a dashed circle (or sector) and a dashed blue line to its
goal (a red star), humans as orange discs when at least one robot sees them and black otherwise,
constant-velocity predictions as small open circles and past trajectories as fading lines. Static obstacles
(walls, boxes, pillars: the world's :class:`~multicrowdnav.obstacles.ObstacleMap`) are filled grey shapes under
everything else.
:func:`write_video` stores a sequence of frames as a looping GIF or an MP4.

Only :mod:`PIL.ImageDraw` and numpy are used (no matplotlib): a frame with 5 robots and 20 humans at
640x640 takes a few milliseconds. All line work (dashed circles, sectors, goal lines, trails) is sampled
along the segments and painted into the image array with numpy; discs, stars and text use PIL.

World coordinates are metres with x to the right and y up; the view is the square
``[-extent, extent]^2`` centred on the origin (a non-square image shows more along its longer side).
Anything outside the view is clipped.
"""

from __future__ import annotations

import functools
import importlib.util
import math
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from multicrowdnav.obstacles import ObstacleMap
from multicrowdnav.world import ACTIVE, COLLIDED, REACHED_GOAL, World

RGB = tuple[int, int, int]

WHITE: RGB = (255, 255, 255)
#: Fill of an active robot.
ROBOT_GREEN: RGB = (40, 160, 60)
#: Fill of a robot that finished its episode (reached goal, collided or timed out).
ROBOT_FINISHED_FILL: RGB = (170, 218, 178)
ROBOT_OUTLINE: RGB = (20, 95, 35)
#: Outline of a robot that reached its goal.
REACHED_OUTLINE: RGB = (40, 160, 60)
#: Outline of a robot that timed out.
TIMED_OUT_OUTLINE: RGB = (110, 110, 110)
#: Outline of a robot that collided.
COLLIDED_RED: RGB = (220, 20, 20)
#: Human seen by at least one robot.
HUMAN_SEEN: RGB = (255, 140, 0)
#: Human seen by no robot.
HUMAN_UNSEEN: RGB = (0, 0, 0)
GOAL_RED: RGB = (230, 20, 20)
GOAL_OUTLINE: RGB = (150, 0, 0)
GOAL_LINE_BLUE: RGB = (40, 90, 225)
FOV_COLOR: RGB = (70, 150, 90)
GRID_COLOR: RGB = (236, 236, 236)
BORDER_COLOR: RGB = (170, 170, 170)
TEXT_COLOR: RGB = (0, 0, 0)
#: Fill and outline of static obstacles.
OBSTACLE_FILL: RGB = (150, 150, 158)
OBSTACLE_OUTLINE: RGB = (85, 85, 95)
#: Half-width of the view [m] of an environment's frame; it grows (up to the largest) to show every obstacle.
DEFAULT_EXTENT = 10.0
MAX_AUTO_EXTENT = 30.0

_VIDEO_EXTENSIONS = (".gif", ".mp4")
_SAMPLE_STEP = 0.75  # [px] spacing of line samples; < 1 keeps sampled lines 8-connected


def _check_int(name: str, value: Any, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}={value!r} must be an integer")
    if not low <= value <= high:
        raise ValueError(f"{name}={value!r} is out of range; allowed: integers in [{low}, {high}]")


def _check_real(name: str, value: Any, low: float, high: float, *, low_inclusive: bool = True) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}={value!r} must be a real number")
    if not math.isfinite(value):
        raise ValueError(f"{name}={value!r} must be finite")
    low_ok = value >= low if low_inclusive else value > low
    if not (low_ok and value <= high):
        left = "[" if low_inclusive else "("
        raise ValueError(f"{name}={value!r} is out of range; allowed: {left}{low:g}, {high:g}]")


@dataclass(frozen=True, kw_only=True)
class RenderSettings:
    """Image size, view and trail length of :func:`render_frame`.

    :param width: image width [px], in [16, 8192]
    :param height: image height [px], in [16, 8192]
    :param extent: half-width of the shown square [m], centred on the origin, in (0, 1e4]
    :param trail_length: number of past steps of trail drawn (fading with age), in [0, 100000]; 0 draws none
    :param grid_spacing: spacing of the light background grid [m], in [0, 1e4]; 0 draws no grid
    """

    width: int = 640
    height: int = 640
    extent: float = 10.0
    trail_length: int = 20
    grid_spacing: float = 1.0

    def __post_init__(self) -> None:
        _check_int("width", self.width, 16, 8192)
        _check_int("height", self.height, 16, 8192)
        _check_real("extent", self.extent, 0.0, 1e4, low_inclusive=False)
        _check_int("trail_length", self.trail_length, 0, 100_000)
        _check_real("grid_spacing", self.grid_spacing, 0.0, 1e4)

    @property
    def scale(self) -> float:
        """Pixels per metre: the square ``[-extent, extent]^2`` fits the shorter image side."""
        return min(self.width, self.height) / (2.0 * self.extent)


# ----------------------------------------------------------------------------------------------------------
# Geometry helpers (all vectorised, in pixel coordinates unless stated otherwise)
# ----------------------------------------------------------------------------------------------------------


def _to_pixels(xy: np.ndarray, settings: RenderSettings) -> np.ndarray:
    """World positions (..., 2) [m] -> float pixel positions (..., 2), x to the right and y up."""
    scale = settings.scale
    out = np.empty(np.shape(xy), dtype=np.float64)
    out[..., 0] = 0.5 * settings.width + xy[..., 0] * scale
    out[..., 1] = 0.5 * settings.height - xy[..., 1] * scale
    return out


def _in_view(points: np.ndarray, margin: np.ndarray | float, settings: RenderSettings) -> np.ndarray:
    """Mask of finite pixel positions (..., 2) that lie within ``margin`` [px] of the image.

    Used to skip shapes that cannot touch the image (PIL would clip them anyway, but far-away or
    non-finite coordinates are not safe to hand to it).
    """
    x, y = points[..., 0], points[..., 1]
    with np.errstate(invalid="ignore"):
        return (
            (x >= -margin) & (x <= settings.width + margin) & (y >= -margin) & (y <= settings.height + margin)
        )


@functools.lru_cache(maxsize=4096)
def _blend(color: RGB, towards: RGB, amount: float) -> RGB:
    """Colour ``(1 - amount) * color + amount * towards``, rounded to ints."""
    return tuple(int(round(c + (t - c) * amount)) for c, t in zip(color, towards, strict=True))  # type: ignore[return-value]


def _clip_segments(
    start: np.ndarray, end: np.ndarray, phase: np.ndarray, low: np.ndarray, high: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Liang-Barsky clip of segments to the box ``[low, high]``.

    :param start: (S, 2) segment starts [px]
    :param end: (S, 2) segment ends [px]
    :param phase: (S,) arc length along the dash pattern at each start [px]
    :param low: (2,) lower corner of the box [px]
    :param high: (2,) upper corner of the box [px]
    :return: clipped ``(start, end, phase, index)`` of the segments that intersect the box, ``index`` (S',)
        being their positions in the input
    """
    delta = end - start
    t0 = np.zeros(len(start))
    t1 = np.ones(len(start))
    keep = np.all(np.isfinite(start) & np.isfinite(end), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis in range(2):
            d = delta[:, axis]
            p = start[:, axis]
            parallel = d == 0.0
            keep &= ~(parallel & ((p < low[axis]) | (p > high[axis])))
            ta = (low[axis] - p) / d
            tb = (high[axis] - p) / d
            t_enter = np.where(parallel, -np.inf, np.minimum(ta, tb))
            t_exit = np.where(parallel, np.inf, np.maximum(ta, tb))
            t0 = np.maximum(t0, t_enter)
            t1 = np.minimum(t1, t_exit)
    keep &= t0 <= t1
    index = np.flatnonzero(keep)
    start, delta, phase, t0, t1 = start[keep], delta[keep], phase[keep], t0[keep], t1[keep]
    length = np.hypot(delta[:, 0], delta[:, 1])
    new_start = start + t0[:, None] * delta
    new_end = start + t1[:, None] * delta
    return new_start, new_end, phase + t0 * length, index


def _sample_segments(
    start: np.ndarray,
    end: np.ndarray,
    width: int,
    image_size: tuple[int, int],
    *,
    phase: np.ndarray | None = None,
    dash: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels covered by many (optionally dashed) straight segments, computed at once with numpy.

    Each segment is clipped to the image, sampled every ``_SAMPLE_STEP`` pixels, and every sample inside a
    dash becomes a ``width x width`` block of pixels.

    :param start: (S, 2) segment starts [px]
    :param end: (S, 2) segment ends [px]
    :param width: line width [px], >= 1
    :param image_size: ``(width, height)`` of the image [px]
    :param phase: (S,) position of each segment start along its path's dash pattern [px]; zeros if None
    :param dash: ``(on, off)`` lengths of the dash pattern [px]; None draws solid lines
    :return: ``(points, segment)``: (P, 2) int32 pixel coordinates and (P,) index of the segment of each
    """
    n_segments = len(start)
    if phase is None:
        phase = np.zeros(n_segments)
    low = np.full(2, -float(width))
    high = np.asarray(image_size, dtype=np.float64) + width
    start, end, phase, index = _clip_segments(start, end, phase, low, high)
    if len(start) == 0:
        return np.zeros((0, 2), dtype=np.int32), np.zeros(0, dtype=np.int64)
    delta = end - start
    length = np.hypot(delta[:, 0], delta[:, 1])
    counts = (length // _SAMPLE_STEP).astype(np.int64) + 1
    segment = np.repeat(np.arange(len(start)), counts)
    first = np.cumsum(counts) - counts
    arc = (np.arange(int(counts.sum())) - np.repeat(first, counts)) * _SAMPLE_STEP
    if dash is not None:
        on, off = dash
        inside = np.mod(phase[segment] + arc, on + off) < on
        segment, arc = segment[inside], arc[inside]
    fraction = arc / np.maximum(length[segment], 1e-12)
    points = np.rint(start[segment] + fraction[:, None] * delta[segment] - 0.5 * (width - 1)).astype(np.int32)
    segment = index[segment]
    if width > 1:
        offsets = np.stack(np.meshgrid(np.arange(width), np.arange(width)), axis=-1).reshape(1, -1, 2)
        points = (points[:, None, :] + offsets.astype(np.int32)).reshape(-1, 2)
        segment = np.repeat(segment, width * width)
    return points, segment


def _paint(canvas: np.ndarray, points: np.ndarray, color: RGB) -> None:
    """Set the given pixels of ``canvas`` to ``color``, ignoring those outside the image.

    :param canvas: (height, width, 3) uint8 image, modified in place
    :param points: (P, 2) int pixel coordinates (x, y)
    :param color: RGB colour
    """
    x, y = points[:, 0], points[:, 1]
    inside = (x >= 0) & (x < canvas.shape[1]) & (y >= 0) & (y < canvas.shape[0])
    canvas[y[inside], x[inside]] = color


def _stroke(
    canvas: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    color: RGB,
    width: int,
    *,
    phase: np.ndarray | None = None,
    dash: tuple[float, float] | None = None,
) -> None:
    """Paint many (optionally dashed) segments of one colour at once.

    :param canvas: (height, width, 3) uint8 image, modified in place
    :param start: (S, 2) segment starts [px]
    :param end: (S, 2) segment ends [px]
    :param color: RGB colour
    :param width: line width [px], >= 1
    :param phase: see :func:`_sample_segments`
    :param dash: see :func:`_sample_segments`
    """
    if len(start) == 0:
        return
    size = (canvas.shape[1], canvas.shape[0])
    points, _ = _sample_segments(start, end, width, size, phase=phase, dash=dash)
    _paint(canvas, points, color)


def _polyline_segments(
    paths: Sequence[np.ndarray], dash: tuple[float, float] | None, closed: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate polylines into segments with the dash phase running continuously along each path.

    For closed paths the dash period is stretched slightly so that a whole number of dashes fits.

    :param paths: polylines, each (M_i, 2) [px]
    :param dash: ``(on, off)`` dash lengths [px] or None
    :param closed: whether each path is closed (its last vertex equals its first)
    :return: ``(start, end, phase)``: (S, 2) segment starts and ends [px] and (S,) dash phase [px]
    """
    starts, ends, phases = [], [], []
    for path in paths:
        if len(path) < 2:
            continue
        seg_start, seg_end = path[:-1], path[1:]
        length = np.hypot(*(seg_end - seg_start).T)
        cum = np.concatenate(([0.0], np.cumsum(length)[:-1]))
        if dash is not None and closed:
            period = dash[0] + dash[1]
            total = float(length.sum())
            n_dashes = max(1, round(total / period))
            cum = cum * (n_dashes * period / total) if total > 0 else cum
        starts.append(seg_start)
        ends.append(seg_end)
        phases.append(cum)
    if not starts:
        empty = np.zeros((0, 2))
        return empty, empty, np.zeros(0)
    return np.concatenate(starts), np.concatenate(ends), np.concatenate(phases)


def _fov_paths(
    centers: np.ndarray, radii: np.ndarray, headings: np.ndarray, fov_deg: float
) -> list[np.ndarray]:
    """Outline of each robot's field of view in pixels.

    :param centers: (R, 2) robot centres [px]
    :param radii: (R,) field-of-view radii [px]
    :param headings: (R,) headings [rad], counter-clockwise from +x in world coordinates
    :param fov_deg: field-of-view angle [deg]; 360 gives circles, less gives sectors (centre, arc, centre)
    :return: list of R closed polylines (M, 2) [px]
    """
    paths = []
    full = fov_deg >= 360.0
    half = 0.5 * math.radians(fov_deg)
    for center, radius, heading in zip(centers, radii, headings, strict=True):
        span = 2.0 * math.pi if full else 2.0 * half
        n_vertices = max(8, math.ceil(span * radius / 3.0))  # one vertex every ~3 px of arc
        if full:
            angles = np.linspace(0.0, 2.0 * math.pi, n_vertices + 1)
        else:
            angles = np.linspace(heading - half, heading + half, n_vertices + 1)
        arc = np.stack([center[0] + radius * np.cos(angles), center[1] - radius * np.sin(angles)], axis=1)
        paths.append(arc if full else np.concatenate([center[None], arc, center[None]]))
    return paths


# 10 vertices of a unit 5-point star pointing up, in pixel orientation (y down).
_STAR_ANGLES = 0.5 * math.pi + np.arange(10) * (math.pi / 5.0)
_STAR_RADII = np.where(np.arange(10) % 2 == 0, 1.0, 0.42)
_UNIT_STAR = np.stack([_STAR_RADII * np.cos(_STAR_ANGLES), -_STAR_RADII * np.sin(_STAR_ANGLES)], axis=1)


@functools.lru_cache(maxsize=8)
def _background(settings: RenderSettings) -> np.ndarray:
    """Read-only (height, width, 3) uint8 white image with the light grid and a border."""
    image = Image.new("RGB", (settings.width, settings.height), WHITE)
    draw = ImageDraw.Draw(image)
    width, height = settings.width, settings.height
    step_px = settings.grid_spacing * settings.scale
    if settings.grid_spacing > 0 and step_px >= 4.0:
        for axis, size in ((0, width), (1, height)):
            k_max = int((0.5 * size) // step_px)
            for k in range(-k_max, k_max + 1):
                c = 0.5 * size + k * step_px
                line = [c, 0, c, height] if axis == 0 else [0, c, width, c]
                draw.line(line, fill=GRID_COLOR, width=1)
    draw.rectangle([0, 0, width - 1, height - 1], outline=BORDER_COLOR, width=1)
    array = np.array(image)
    array.flags.writeable = False
    return array


@functools.lru_cache(maxsize=8)
def _font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    """PIL's default font at ``size`` px (the bitmap fallback when FreeType is unavailable)."""
    return ImageFont.load_default(size=size)


def _draw_obstacles(canvas: np.ndarray, obstacles: ObstacleMap, settings: RenderSettings, width: int) -> np.ndarray:
    """Paint the obstacles (polygons and circles, filled) onto ``canvas``.

    :param canvas: (height, width, 3) uint8 image
    :param obstacles: the scene's obstacles [m]
    :param settings: view
    :param width: outline width [px]
    :return: the painted (height, width, 3) uint8 image (a new array)
    """
    image = Image.fromarray(canvas)
    draw = ImageDraw.Draw(image)
    size = np.array([settings.width, settings.height], dtype=np.float64)
    for p in range(obstacles.n_polygons):
        vertices = _to_pixels(obstacles.vertex[obstacles.polygon_start[p]: obstacles.polygon_start[p + 1]], settings)
        if (vertices.max(axis=0) < 0).any() or (vertices.min(axis=0) > size).any():
            continue  # wholly outside the view
        # PIL takes coordinates far outside the image; clamping only absurd ones (beyond int32) keeps it safe
        vertices = np.clip(vertices, -1e6, 1e6)
        draw.polygon(vertices.ravel().tolist(), fill=OBSTACLE_FILL, outline=OBSTACLE_OUTLINE, width=width)
    centers = _to_pixels(obstacles.circle_center, settings)
    radii = obstacles.circle_radius * settings.scale
    for center, radius in zip(centers, radii, strict=True):
        if not _in_view(center, radius, settings):
            continue
        box = [center[0] - radius, center[1] - radius, center[0] + radius, center[1] + radius]
        draw.ellipse(box, fill=OBSTACLE_FILL, outline=OBSTACLE_OUTLINE, width=width)
    return np.array(image)


def _draw_trails(
    canvas: np.ndarray,
    trail: np.ndarray,
    world: World,
    colors: Sequence[RGB],
    settings: RenderSettings,
    width: int,
) -> None:
    """Draw past trajectories, joined to the current positions, fading towards white with age.

    :param canvas: (height, width, 3) uint8 image, modified in place
    :param trail: (T, n, 2) past positions, oldest first [m] (already cut to ``settings.trail_length``)
    :param world: current state (positions, v_pref and time step for the teleport test)
    :param colors: (n,) base colour of each entity
    :param settings: view and trail length
    :param width: line width [px]
    """
    path = np.concatenate([trail, world.position[None]], axis=0)  # (T + 1, n, 2) m
    n_steps, n = len(path) - 1, path.shape[1]
    if n_steps == 0 or n == 0:
        return
    jump = np.maximum(1.0, 3.0 * world.v_pref * world.time_step)  # (n,) m
    step_len = np.linalg.norm(np.diff(path, axis=0), axis=-1)  # (T, n) m
    valid = (np.isfinite(step_len) & (step_len <= jump[None, :])).ravel()
    path_px = _to_pixels(path, settings)
    start = path_px[:-1].reshape(-1, 2)[valid]
    end = path_px[1:].reshape(-1, 2)[valid]
    palette = sorted(set(colors))
    n_tones = n_steps * len(palette)
    color_id = np.array([palette.index(c) for c in colors], dtype=np.int64)  # (n,)
    # tone = step * len(palette) + colour: larger tones are newer and win where trails overlap
    tone = (np.repeat(np.arange(n_steps), n) * len(palette) + np.tile(color_id, n_steps))[valid]
    table = np.empty((n_tones, 3), dtype=np.uint8)  # RGB of each tone
    for t in range(n_tones):
        age = n_steps - 1 - t // len(palette)  # 0 = newest segment
        amount = 0.15 + 0.75 * age / max(settings.trail_length, 1)
        table[t] = _blend(palette[t % len(palette)], WHITE, round(amount, 4))

    height, width_px = canvas.shape[:2]
    points, segment = _sample_segments(start, end, width, (width_px, height))
    x, y = points[:, 0].astype(np.int64), points[:, 1].astype(np.int64)
    inside = (x >= 0) & (x < width_px) & (y >= 0) & (y < height)
    if not inside.any():
        return
    # keep, for every covered pixel, only its newest tone (sort by pixel, then tone)
    key = np.sort((y[inside] * width_px + x[inside]) * n_tones + tone[segment[inside]])
    pixel = key // n_tones
    last = np.append(pixel[1:] != pixel[:-1], True)
    canvas.reshape(-1, 3)[pixel[last]] = table[key[last] % n_tones]


# ----------------------------------------------------------------------------------------------------------
# Input checks
# ----------------------------------------------------------------------------------------------------------


def _check_array(name: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """Return ``value`` as an array, raising ``ValueError`` unless it has ``shape`` (None = any size)."""
    array = np.asarray(value)
    ok = array.ndim == len(shape) and all(
        s is None or s == a for s, a in zip(shape, array.shape, strict=True)
    )
    if not ok:
        expected = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} has shape {array.shape}; expected {expected}")
    return array


# ----------------------------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------------------------


def render_frame(
    world: World,
    *,
    seen_by_robots: np.ndarray,
    predictions: np.ndarray | None,
    trail: np.ndarray | None,
    robot_fov_deg: float,
    robot_sensor_range: float,
    settings: RenderSettings = RenderSettings(),  # noqa: B008 (frozen, immutable default)
    title: str | None = None,
    paths: Sequence[np.ndarray | None] | None = None,
    legend: bool = False,
) -> np.ndarray:
    """Render one world state as an RGB image.

    Layers, bottom to top: grid, obstacles (``world.obstacles``, filled grey), trails, fields of view and goal
    lines of active robots, goal stars, predictions, humans, robots, robot indices, title. A robot whose status is not
    :data:`~multicrowdnav.world.ACTIVE` is drawn light green with an outline (green: reached its goal,
    red: collided, grey: timed out); its field of view and goal line are not drawn and its goal star is
    pale. Trail segments longer than ``max(1 m, 3 v_pref dt)`` are treated as teleports (respawns) and
    skipped, as are non-finite positions.

    :param world: the state to draw (read only)
    :param seen_by_robots: (n,) bool, entity seen by at least one robot: humans are orange if True and black
        otherwise (ignored for robots)
    :param predictions: (n, K, 2) predicted future positions [m], drawn as open circles of the entity's
        radius for robots and seen humans; None draws none
    :param trail: (T, n, 2) past positions, oldest first [m]; the last ``settings.trail_length`` rows are
        joined (and connected to the current position) by lines that fade towards white with age;
        None draws none
    :param robot_fov_deg: robot field of view [deg], in (0, 360]; 360 draws a dashed circle of radius
        ``radius + robot_sensor_range``, less draws a dashed sector around the heading
    :param robot_sensor_range: robot sensing range, surface to surface [m], >= 0
    :param settings: image size and view
    :param title: text drawn at the top left (e.g. ``"t = 12.25 s"``); None draws none
    :param paths: per robot, the (k, 2) polyline of its planned path from its position to its goal [m]
        (``robot.waypoints``), drawn as a thin solid line instead of the dashed straight goal line; None (or a None
        entry) draws the straight line
    :param legend: draw a legend in the bottom left corner (robot, its field of view, goal and path, humans seen
        and unseen, finished robots, walls)
    :return: (height, width, 3) uint8 RGB image
    """
    if not isinstance(settings, RenderSettings):
        raise ValueError(f"settings={settings!r} must be a RenderSettings")
    _check_real("robot_fov_deg", robot_fov_deg, 0.0, 360.0, low_inclusive=False)
    _check_real("robot_sensor_range", robot_sensor_range, 0.0, 1e6)
    n, n_robots = world.n_entities, world.n_robots
    seen = _check_array("seen_by_robots", seen_by_robots, (n,)).astype(bool)
    if predictions is not None:
        predictions = _check_array("predictions", predictions, (n, None, 2)).astype(np.float64, copy=False)
    if trail is not None:
        trail = _check_array("trail", trail, (None, n, 2)).astype(np.float64, copy=False)

    width, height, scale = settings.width, settings.height, settings.scale
    stroke = max(1, round(min(width, height) / 400))  # default line width [px]: 2 at 640 px
    canvas = _background(settings).copy()  # line work is painted with numpy, shapes and text with PIL
    obstacles = getattr(world, "obstacles", None)
    if obstacles is not None and not obstacles.empty:
        canvas = _draw_obstacles(canvas, obstacles, settings, stroke)

    centers = _to_pixels(world.position, settings)  # (n, 2) px
    radii = np.maximum(world.radius * scale, 1.0)  # (n,) px
    visible = np.isfinite(radii) & _in_view(centers, radii, settings)
    status = np.asarray(world.robot_status)
    active = status == ACTIVE  # (n_robots,)

    colors: list[RGB] = [ROBOT_GREEN] * n_robots + [
        HUMAN_SEEN if s else HUMAN_UNSEEN for s in seen[n_robots:].tolist()
    ]

    # --- trails: every segment sampled at once, then painted tone by tone, oldest first
    if trail is not None and settings.trail_length > 0 and len(trail) > 0:
        _draw_trails(canvas, trail[-settings.trail_length :], world, colors, settings, stroke)

    robot_idx = np.flatnonzero(active & visible[:n_robots])

    # --- fields of view (dashed circle or sector) and goal lines of active robots
    if len(robot_idx):
        fov_radius = (world.radius[robot_idx] + robot_sensor_range) * scale
        fov = _fov_paths(centers[robot_idx], fov_radius, world.heading[robot_idx], robot_fov_deg)
        dash = (7.0 * stroke, 5.0 * stroke)
        start, end, phase = _polyline_segments(fov, dash, closed=True)
        _stroke(canvas, start, end, FOV_COLOR, stroke, phase=phase, dash=dash)
        planned = [i for i in robot_idx.tolist() if paths is not None and paths[i] is not None and len(paths[i]) > 1]
        straight = np.array([i for i in robot_idx.tolist() if i not in planned], dtype=np.int64)
        if len(straight):
            goal_px = _to_pixels(world.goal[straight], settings)
            _stroke(
                canvas, centers[straight], goal_px, GOAL_LINE_BLUE, stroke, dash=(5.0 * stroke, 4.0 * stroke)
            )
        for i in planned:  # the planned path, a thin solid line round the walls
            polyline = _to_pixels(np.asarray(paths[i], dtype=np.float64), settings)
            _stroke(canvas, polyline[:-1], polyline[1:], GOAL_LINE_BLUE, max(1, stroke // 2))

    image = Image.fromarray(canvas)
    draw = ImageDraw.Draw(image)

    # --- goal stars of all robots
    star_radius = max(6.0, 0.3 * scale)
    goals_px = _to_pixels(world.goal[:n_robots], settings)
    for i in range(n_robots):
        if not _in_view(goals_px[i], star_radius, settings):
            continue
        polygon = (goals_px[i] + star_radius * _UNIT_STAR).ravel().tolist()
        if active[i]:
            draw.polygon(polygon, fill=GOAL_RED, outline=GOAL_OUTLINE)
        else:
            draw.polygon(polygon, fill=_blend(GOAL_RED, WHITE, 0.6), outline=_blend(GOAL_OUTLINE, WHITE, 0.5))

    # --- predictions of robots and seen humans
    if predictions is not None and predictions.shape[1] > 0:
        shown = visible & ((np.arange(n) < n_robots) | seen)
        pred_px = _to_pixels(predictions, settings)  # (n, K, 2)
        k_count = predictions.shape[1]
        for i in np.flatnonzero(shown).tolist():
            r = radii[i]
            boxes = np.concatenate([pred_px[i] - r, pred_px[i] + r], axis=1)  # (K, 4) ellipse boxes
            for k in np.flatnonzero(_in_view(pred_px[i], r, settings)).tolist():
                tone = _blend(colors[i], WHITE, 0.45 + 0.35 * k / max(k_count - 1, 1))
                draw.ellipse(boxes[k].tolist(), outline=tone, width=1)

    # --- humans, then robots on top
    boxes = np.concatenate([centers - radii[:, None], centers + radii[:, None]], axis=1).tolist()
    for i in range(n_robots, n):
        if visible[i]:
            draw.ellipse(boxes[i], fill=colors[i])
    for i in range(n_robots):
        if not visible[i]:
            continue
        if active[i]:
            draw.ellipse(boxes[i], fill=ROBOT_GREEN, outline=ROBOT_OUTLINE, width=1)
            cx, cy = centers[i]
            r = radii[i]
            c, s = math.cos(world.heading[i]), -math.sin(world.heading[i])
            if r >= 4.0 and math.isfinite(c) and math.isfinite(s):
                draw.line(
                    [cx + 0.45 * r * c, cy + 0.45 * r * s, cx + 0.95 * r * c, cy + 0.95 * r * s],
                    fill=ROBOT_OUTLINE,
                    width=stroke,
                )
        else:
            outline = {REACHED_GOAL: REACHED_OUTLINE, COLLIDED: COLLIDED_RED}.get(
                int(status[i]), TIMED_OUT_OUTLINE
            )
            line_width = 2 * stroke if status[i] == COLLIDED else stroke
            draw.ellipse(boxes[i], fill=ROBOT_FINISHED_FILL, outline=outline, width=line_width)

    # --- robot indices
    label_size = max(8, round(min(width, height) / 48))
    label_font = _font(label_size)
    for i in range(n_robots):
        if visible[i]:
            r = radii[i]
            x, y = centers[i, 0] + 0.75 * r + 1.0, centers[i, 1] - 0.75 * r - label_size
            draw.text((x, y), str(i), fill=TEXT_COLOR, font=label_font)

    if title:
        title_size = max(10, round(min(width, height) / 36))
        draw.text((8, 6), title, fill=TEXT_COLOR, font=_font(title_size))
    if legend:
        _draw_legend(draw, width, height, walls=obstacles is not None and not obstacles.empty)

    return np.asarray(image)


#: the legend's entries: (kind of mark, fill, outline, text)
_LEGEND = (
    ("disc", ROBOT_GREEN, ROBOT_OUTLINE, "robot (index)"),
    ("dash", FOV_COLOR, None, "its field of view"),
    ("star", GOAL_RED, GOAL_OUTLINE, "its goal"),
    ("line", GOAL_LINE_BLUE, None, "way to the goal (planned path)"),
    ("disc", HUMAN_SEEN, None, "human seen by a robot"),
    ("disc", HUMAN_UNSEEN, None, "human no robot sees"),
    ("disc", ROBOT_FINISHED_FILL, REACHED_OUTLINE, "robot at its goal"),
    ("disc", ROBOT_FINISHED_FILL, COLLIDED_RED, "robot that collided"),
    ("box", OBSTACLE_FILL, OBSTACLE_OUTLINE, "wall, obstacle"),
)


def _draw_legend(draw: ImageDraw.ImageDraw, width: int, height: int, walls: bool) -> None:
    """The legend of :func:`render_frame`, in a white box at the bottom left (the wall entry only with ``walls``)."""
    entries = [entry for entry in _LEGEND if walls or entry[0] != "box"]
    size = max(8, round(min(width, height) / 56))
    font = _font(size)
    row = round(size * 1.5)
    text_width = max(draw.textlength(text, font=font) for *_, text in entries)
    box_w, box_h = int(2.6 * size + text_width + 8), row * len(entries) + 8
    x0, y0 = 6, height - box_h - 6
    draw.rectangle([x0, y0, x0 + box_w, y0 + box_h], fill=WHITE, outline=BORDER_COLOR)
    for k, (kind, fill, outline, text) in enumerate(entries):
        cx, cy = x0 + 4 + size, y0 + 4 + k * row + row / 2
        r = size / 2
        if kind == "disc":
            draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=fill, outline=outline, width=2 if outline else 0)
        elif kind == "star":
            draw.polygon((np.array([cx, cy]) + r * 1.2 * _UNIT_STAR).ravel().tolist(), fill=fill, outline=outline)
        elif kind == "box":
            draw.rectangle([cx - r, cy - r, cx + r, cy + r], fill=fill, outline=outline)
        elif kind == "dash":
            for start in (cx - 1.3 * r, cx + 0.3 * r):
                draw.line([start, cy, start + r, cy], fill=fill, width=2)
        else:
            draw.line([cx - 1.3 * r, cy, cx + 1.3 * r, cy], fill=fill, width=2)
        draw.text((x0 + 2.6 * size + 4, cy - size / 2 - 1), text, fill=TEXT_COLOR, font=font)


def write_video(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = 4.0) -> Path:
    """Write frames as a looping GIF (Pillow) or an MP4 (imageio with its ffmpeg plugin).

    The file is written to a temporary file in the target directory and moved into place with
    :func:`os.replace`, so readers never see a partial file. Pillow merges identical consecutive GIF frames
    into one frame of longer duration.

    :param frames: non-empty sequence of (height, width, 3) uint8 RGB images of one shape
    :param path: output file, ending in ``.gif`` or ``.mp4``; its directory must exist
    :param fps: frames per second, in (0, 1000]
    :return: the written path
    :raises ValueError: unknown extension, no frames, bad frame shapes or bad fps
    :raises RuntimeError: ``.mp4`` requested but the imageio ffmpeg plugin (``imageio-ffmpeg``) is missing
    """
    path = Path(path)
    extension = path.suffix.lower()
    if extension not in _VIDEO_EXTENSIONS:
        raise ValueError(
            f"path={str(path)!r} has an unsupported extension; allowed: {list(_VIDEO_EXTENSIONS)}"
        )
    _check_real("fps", fps, 0.0, 1000.0, low_inclusive=False)
    if len(frames) == 0:
        raise ValueError("frames is empty; at least one frame is needed")
    arrays = [np.asarray(frame) for frame in frames]
    shape = arrays[0].shape
    for k, frame in enumerate(arrays):
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(
                f"frames[{k}] has shape {frame.shape} and dtype {frame.dtype}; expected (H, W, 3) uint8"
            )
        if frame.shape != shape:
            raise ValueError(f"frames[{k}] has shape {frame.shape} but frames[0] has {shape}")
    if extension == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise RuntimeError(
            f"cannot write {str(path)!r}: MP4 needs imageio's ffmpeg plugin; "
            "install it with `pip install imageio-ffmpeg` or write a .gif instead"
        )

    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=extension)
    os.close(fd)
    try:
        if extension == ".gif":
            images = [Image.fromarray(frame) for frame in arrays]
            images[0].save(
                tmp_name,
                format="GIF",
                save_all=True,
                append_images=images[1:],
                duration=max(10, round(1000.0 / fps)),
                loop=0,
            )
        else:
            import imageio.v2 as imageio

            try:
                imageio.mimwrite(tmp_name, arrays, format="FFMPEG", fps=fps, macro_block_size=2)
            except ImportError as error:  # pragma: no cover - depends on the installation
                raise RuntimeError(
                    f"cannot write {str(path)!r}: imageio's ffmpeg plugin failed to load ({error}); "
                    "install `imageio-ffmpeg` or write a .gif instead"
                ) from error
        # mkstemp makes the file private (0600): give the video the mode any other new file gets (the umask's)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_name, 0o666 & ~umask)
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return path


def render_state(
    world: World,
    config: Any,
    sees: np.ndarray,
    predictions: np.ndarray,
    trail: np.ndarray | None,
    paths: Sequence[np.ndarray | None] | None = None,
    legend: bool = True,
) -> np.ndarray:
    """The frame an environment renders: :func:`render_frame` with what its robots see and its config.

    :param world: state to draw
    :param config: the environment's :class:`~multicrowdnav.MultiCrowdNavConfig` (robot FoV and range)
    :param sees: (n, n) bool visibility; entities seen by some robot are highlighted
    :param predictions: (n, K, 2) predicted positions [m]
    :param trail: (T, n, 2) past positions [m], or None
    :param paths: the robots' planned paths (see :func:`render_frame`), or None
    :param legend: draw the legend (``--no-legend`` turns it off)
    """
    settings = RenderSettings()
    obstacles = getattr(world, "obstacles", None)
    if obstacles is not None and not obstacles.empty:  # show the whole scene, up to MAX_AUTO_EXTENT
        x0, y0, x1, y1 = obstacles.bounds()
        reach = max(abs(x0), abs(y0), abs(x1), abs(y1)) + 0.5
        if reach > DEFAULT_EXTENT:
            settings = RenderSettings(extent=min(reach, MAX_AUTO_EXTENT))
    return render_frame(
        world,
        seen_by_robots=sees[world.robots].any(axis=0),
        predictions=predictions,
        trail=trail,
        robot_fov_deg=config.robot.fov_deg,
        robot_sensor_range=config.robot.sensor_range,
        settings=settings,
        title=f"t = {world.time:.2f} s",
        paths=paths,
        legend=legend,
    )
