"""Per-robot observations: the MultiSoc input ``s^j = [w^j, G^j]`` as fixed-size arrays.

Layout of the observation of robot ``j`` (a ``gymnasium.spaces.Dict`` of float32 Boxes; ``N = 1 +
max_observed`` node slots, ``K = n_predictions`` and ``L`` labels: 2 in a scene without obstacles, 3 with
obstacles), independent of the number of robots, humans and obstacles:

``ego`` (9,)
    intrinsic vector ``w^j``: ``[p_x, p_y, v_x, v_y, g_x - p_x, g_y - p_y, theta, radius, v_pref]`` with
    position [m], velocity [m/s], goal relative to the position [m], heading [rad] in (-pi, pi], radius [m]
    and preferred speed [m/s].
``nodes`` (N, 2 (K + 1) + L)
    one row per node slot. Slot 0 is robot ``j`` itself; slots ``1..`` are the other nodes robot ``j``
    senses, nearest first. Columns ``[2m, 2m + 1]`` hold the node's position at ``t + m`` (``m = 0`` now,
    ``m = 1..K`` constant-velocity predictions) relative to robot ``j``'s current position [m]; the last
    ``L`` columns are the one-hot label ``[is_robot, is_human]``, or ``[is_robot, is_human, is_obstacle]``
    with obstacles. Empty slots are zero.
``node_mask`` (N,)
    1 for a filled slot, 0 for padding.
``visibility`` (N, N)
    the paper's ``M^j`` restricted to the slots: ``[a, b] = 1`` when the entity in slot ``a`` sees the one
    in slot ``b`` (every node in a slot is seen by robot ``j``); diagonal 1 for filled slots; 0 on padding.

``wall_rays`` (n_rays,), only with ``robot.wall_rays = n_rays > 0``
    the range profile of the static obstacles from robot ``j`` (:func:`~multicrowdnav.sensing.wall_rays`; humans
    and robots are not in it): ray ``k`` leaves the robot's centre at ``2 pi k / n_rays`` from the world's x axis
    (the frame of ``nodes``: translated to the robot, not rotated with its heading); its value is the distance to
    the first obstacle along it over the reach ``radius + sensor_range``, in [0, 1] (1: nothing within reach, as on
    every ray of a scene without obstacles; 0 on every ray for a centre inside an obstacle).

Entities (robots and humans) that robot ``j`` sees but that do not fit in the slots are dropped (the
farthest ones); their count is returned as ``n_unobserved`` and reported by the environment in the info.

With obstacles (:mod:`multicrowdnav.obstacles`), walls also block lines of sight (see
:mod:`multicrowdnav.sensing`), and the obstacle points robot ``j`` senses (the nearest point of each polygon
edge and of each circle that it can see, :class:`~multicrowdnav.sensing.ObstacleNodes`) are nodes too:

* they share the slots with the entities, all ordered by the distance from robot ``j``'s centre to the
  node's current position (ties: entities first, in entity order, then obstacle points);
* their predicted positions are the current one (they are static) and their label is ``is_obstacle``;
* in ``visibility``, robot ``j`` (slot 0) sees every obstacle node and an obstacle node sees only itself:
  its row is 0 off the diagonal, its column 0 but for slot 0 and the diagonal (other entities' views of the
  walls are not part of the graph);
* obstacle points that do not fit in the slots are dropped without being counted in ``n_unobserved``,
  which keeps counting entities only (an entity pushed out of the slots by a nearer wall point counts).

Without obstacles the observation is exactly that of a simulator without the feature (same space, same
arrays, same kernel); without ``robot.wall_rays`` there is no ``wall_rays`` key, and every other key is the same
with it.

:class:`ObservationLayout` is the one statement of this contract: it declares the label columns
(:data:`LABELS_WITHOUT_OBSTACLES` or :data:`LABELS_WITH_OBSTACLES`), the kernels that write the node rows take their
columns from it (:attr:`ObservationLayout.columns`), and the adapters that put observations in another layout
(:mod:`multicrowdnav.adapters`) read it.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numba
import numpy as np
from gymnasium import spaces

#: the label columns of a scene without obstacles, in the order of a ``nodes`` row
LABELS_WITHOUT_OBSTACLES: tuple[str, ...] = ("is_robot", "is_human")
#: the label columns of a scene with obstacles (and of a scene distribution, which may draw one)
LABELS_WITH_OBSTACLES: tuple[str, ...] = ("is_robot", "is_human", "is_obstacle")


class NodeColumns(NamedTuple):
    """The ``nodes`` columns of a layout as plain integers: what the numba kernels take (they take no dataclass).

    The relative position at ``t + m`` (``m = 0`` now, ``m = 1..K`` predicted) [m] is in columns
    ``trajectory_start + 2 m`` (x) and ``trajectory_start + 2 m + 1`` (y); the one-hot label is in
    ``[label_start, label_stop)``.
    """

    #: the x column of the current position
    trajectory_start: int
    #: one past the y column of the last prediction
    trajectory_stop: int
    #: the first label column
    label_start: int
    #: one past the last label column: the width of a node row
    label_stop: int
    #: the ``is_robot`` column
    is_robot: int
    #: the ``is_human`` column
    is_human: int
    #: the ``is_obstacle`` column; -1 in a layout without it
    is_obstacle: int


def _is_integer(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


@dataclass(frozen=True)
class ObservationLayout:
    """Where each quantity sits in a robot's observation (the module docstring describes it in words).

    Code that reads observations (policies, the classical controllers, the tools) takes its indices from here,
    never as bare numbers, and the numba kernels that write or read node columns take :attr:`columns`. The class
    attributes are the same for every config; the rest follows from the number of node slots, of predictions and
    the declared label columns.

    Build it from what declares it: :meth:`for_scene` from a config's numbers and whether the scene has the
    obstacle label. :meth:`from_width` (and :meth:`from_space`, :meth:`from_observation`) is the checked
    constructor for arrays and spaces that declare nothing, such as the observation space of a saved model.

    :param n_nodes: node slots ``N = 1 + max_observed`` (slot 0 is the robot itself)
    :param n_predictions: predicted positions per node ``K`` (>= 0)
    :param label_names: the label columns, in order: :data:`LABELS_WITHOUT_OBSTACLES` (``is_robot``,
        ``is_human``) in a scene without obstacles, :data:`LABELS_WITH_OBSTACLES` (then ``is_obstacle``) in a scene
        with obstacles
    :param n_wall_rays: rays of the :attr:`WALL_RAYS` key (``robot.wall_rays``); 0: no such key
    """

    n_nodes: int
    n_predictions: int
    label_names: tuple[str, ...] = LABELS_WITHOUT_OBSTACLES
    n_wall_rays: int = 0

    #: the keys every observation has
    KEYS: ClassVar[tuple[str, ...]] = ("ego", "nodes", "node_mask", "visibility")
    #: the optional key of the range profile of the static obstacles, (n_wall_rays,) float32 in [0, 1]: the
    #: distance along each ray over the robot's reach (see the module docstring)
    WALL_RAYS: ClassVar[str] = "wall_rays"
    #: the fields of ``ego``, in order
    EGO_FIELDS: ClassVar[tuple[str, ...]] = (
        "position_x", "position_y", "velocity_x", "velocity_y", "goal_x", "goal_y", "heading", "radius", "v_pref",
    )
    #: ``ego`` columns: position [m], velocity [m/s], goal relative to the position [m], heading [rad],
    #: radius [m] and preferred speed [m/s]
    EGO_POSITION: ClassVar[slice] = slice(0, 2)
    EGO_VELOCITY: ClassVar[slice] = slice(2, 4)
    EGO_GOAL: ClassVar[slice] = slice(4, 6)
    EGO_HEADING: ClassVar[int] = 6
    EGO_RADIUS: ClassVar[int] = 7
    EGO_V_PREF: ClassVar[int] = 8
    EGO_SIZE: ClassVar[int] = 9
    #: the label sets the simulator writes: without obstacles, with obstacles
    LABEL_SETS: ClassVar[tuple[tuple[str, ...], ...]] = (LABELS_WITHOUT_OBSTACLES, LABELS_WITH_OBSTACLES)
    #: the accepted numbers of label columns: without obstacles, with obstacles
    LABEL_COUNTS: ClassVar[tuple[int, ...]] = (2, 3)

    def __post_init__(self) -> None:
        if not _is_integer(self.n_nodes) or self.n_nodes < 1:
            raise ValueError(f"n_nodes={self.n_nodes!r} is not allowed; allowed: integers >= 1 (slot 0 is the robot)")
        if not _is_integer(self.n_predictions) or self.n_predictions < 0:
            raise ValueError(f"n_predictions={self.n_predictions!r} is not allowed; allowed: integers >= 0")
        names = tuple(self.label_names) if isinstance(self.label_names, (tuple, list)) else self.label_names
        if names not in self.LABEL_SETS:
            raise ValueError(
                f"label_names={self.label_names!r} is not allowed; allowed: {[list(s) for s in self.LABEL_SETS]}"
            )
        object.__setattr__(self, "label_names", names)  # a list given is kept as the tuple (hashable, comparable)
        if not _is_integer(self.n_wall_rays) or self.n_wall_rays < 0:
            raise ValueError(f"n_wall_rays={self.n_wall_rays!r} is not allowed; allowed: integers >= 0 (0: no "
                             f"{self.WALL_RAYS} key)")

    @classmethod
    def for_scene(cls, n_nodes: int, n_predictions: int, obstacles: bool = False,
                  wall_rays: int = 0) -> ObservationLayout:
        """The layout of a scene's observations.

        :param n_nodes: node slots ``N = 1 + max_observed``
        :param n_predictions: predicted positions per node ``K``
        :param obstacles: the layout of a scene with obstacles (obstacle nodes and the ``is_obstacle`` label)
        :param wall_rays: rays of the ``wall_rays`` key (``robot.wall_rays``); 0: no such key
        """
        return cls(n_nodes, n_predictions, LABELS_WITH_OBSTACLES if obstacles else LABELS_WITHOUT_OBSTACLES,
                   wall_rays)

    @property
    def keys(self) -> tuple[str, ...]:
        """The keys of an observation in this layout: :attr:`KEYS`, then :attr:`WALL_RAYS` when it has rays."""
        return self.KEYS + ((self.WALL_RAYS,) if self.n_wall_rays else ())

    @property
    def n_labels(self) -> int:
        """Label columns ``L``: 2 in a scene without obstacles, 3 in a scene with obstacles."""
        return len(self.label_names)

    @property
    def has_obstacles(self) -> bool:
        """The layout of a scene with obstacles: obstacle nodes, with the ``is_obstacle`` label."""
        return "is_obstacle" in self.label_names

    @property
    def node_size(self) -> int:
        """Width of a node row: current plus predicted relative positions, then the ``L``-way label."""
        return 2 * (self.n_predictions + 1) + self.n_labels

    @property
    def columns(self) -> NodeColumns:
        """The ``nodes`` columns as integers (see :class:`NodeColumns`), for the numba kernels."""
        return _node_columns(self.n_predictions, self.label_names)

    def label_column(self, name: str) -> int:
        """The ``nodes`` column of the label ``name`` (one of :attr:`label_names`).

        :raises ValueError: for a label this layout does not have
        """
        if name not in self.label_names:
            why = " (a scene without obstacles)" if name == "is_obstacle" else ""
            raise ValueError(f"this layout has no {name} column{why}; its labels: {list(self.label_names)}")
        return self.columns.label_start + self.label_names.index(name)

    def node_position(self, step: int = 0) -> slice:
        """``nodes`` columns of the position at ``t + step`` relative to the robot [m] (``step`` 0 is now)."""
        if not 0 <= step <= self.n_predictions:
            raise ValueError(f"step={step!r} is out of range; allowed: integers in [0, {self.n_predictions}]")
        x = self.columns.trajectory_start + 2 * step
        return slice(x, x + 2)

    @property
    def trajectory(self) -> slice:
        """``nodes`` columns of the current and predicted positions (everything but the labels)."""
        return slice(self.columns.trajectory_start, self.columns.trajectory_stop)

    @property
    def label_robot(self) -> int:
        """``nodes`` column of the ``is_robot`` label."""
        return self.label_column("is_robot")

    @property
    def label_human(self) -> int:
        """``nodes`` column of the ``is_human`` label."""
        return self.label_column("is_human")

    @property
    def label_obstacle(self) -> int:
        """``nodes`` column of the ``is_obstacle`` label (layouts with obstacles only).

        :raises ValueError: for the layout of a scene without obstacles, which has no such column
        """
        return self.label_column("is_obstacle")

    @property
    def labels(self) -> slice:
        """``nodes`` columns of the one-hot label (``L`` of them)."""
        return slice(self.columns.label_start, self.columns.label_stop)

    def space(self) -> spaces.Dict:
        """The Dict space of one robot's observation."""
        n, inf = self.n_nodes, np.float32(np.inf)
        boxes = {
            "ego": spaces.Box(-inf, inf, shape=(self.EGO_SIZE,), dtype=np.float32),
            "nodes": spaces.Box(-inf, inf, shape=(n, self.node_size), dtype=np.float32),
            "node_mask": spaces.Box(0.0, 1.0, shape=(n,), dtype=np.float32),
            "visibility": spaces.Box(0.0, 1.0, shape=(n, n), dtype=np.float32),
        }
        if self.n_wall_rays:
            boxes[self.WALL_RAYS] = spaces.Box(0.0, 1.0, shape=(self.n_wall_rays,), dtype=np.float32)
        return spaces.Dict(boxes)

    def check_nodes(self, nodes: np.ndarray) -> None:
        """Check that a batch's ``nodes`` array has this layout.

        :param nodes: (..., N, 2 (K + 1) + L) node rows
        :raises ValueError: when its last two dimensions are not ``(n_nodes, node_size)``
        """
        shape = np.shape(nodes)
        if tuple(shape[-2:]) != (self.n_nodes, self.node_size):
            raise ValueError(
                f"nodes of shape {tuple(shape)} do not have the layout {self}: the last two dimensions must be "
                f"({self.n_nodes}, {self.node_size})"
            )

    @classmethod
    def from_width(cls, n_nodes: int, width: int, n_predictions: int | None = None) -> ObservationLayout:
        """The layout of node rows ``width`` columns wide, checked: for arrays and spaces that declare no labels
        (the observation space of a saved model, a batch of arrays).

        With ``n_predictions`` given, the labels are the ``width - 2 (K + 1)`` columns left, which must be 2 or 3.
        Without it, the width's parity tells the two label sets apart: ``2 (K + 1) + 2`` is even, ``2 (K + 1) + 3``
        odd (a parity that a third label set would make ambiguous).

        :param n_nodes: node slots ``N``
        :param width: columns of a node row
        :param n_predictions: the predictions per node ``K`` when the caller knows them (a config, a model's
            layout); None: read from the width
        :raises ValueError: for a width that no layout has, naming it and the widths allowed
        """
        if not _is_integer(width):
            raise ValueError(f"width={width!r} is not a node width; allowed: integers (the columns of a node row)")
        # cached: the classical controllers and the shield read the layout of every robot's observation each step
        return _layout_from_width(cls, int(n_nodes), int(width), None if n_predictions is None else int(n_predictions))

    @classmethod
    def from_observation(cls, observation: dict[str, np.ndarray],
                         n_predictions: int | None = None) -> ObservationLayout:
        """The layout of one robot's observation (its ``nodes`` array of shape (N, 2 (K + 1) + L)), checked as
        :meth:`from_width` checks it."""
        n_nodes, width = np.shape(observation["nodes"])
        return cls.from_width(n_nodes, width, n_predictions)

    @classmethod
    def from_space(cls, space: spaces.Space, n_predictions: int | None = None) -> ObservationLayout:
        """The layout of an observation space, checked (the node width as :meth:`from_width` checks it).

        :param space: a MultiCrowdNav observation space, such as a saved model's
        :param n_predictions: the predictions per node ``K`` when the caller knows them; None: read from the width
        :raises ValueError: when ``space`` is not a MultiCrowdNav observation space
        """
        problem = None
        if not isinstance(space, spaces.Dict) or not set(cls.KEYS) <= set(space.spaces):
            problem = f"it needs a Dict with keys {list(cls.KEYS)}"
        elif space["ego"].shape != (cls.EGO_SIZE,) or len(space["nodes"].shape) != 2:
            problem = (f"it needs ego of shape ({cls.EGO_SIZE},) and nodes of shape (N, 2 (K + 1) + 2), or "
                       "(N, 2 (K + 1) + 3) with obstacles")
        elif cls.WALL_RAYS in space.spaces and len(space[cls.WALL_RAYS].shape) != 1:
            problem = f"it needs {cls.WALL_RAYS} of shape (n_rays,)"
        else:
            try:
                layout = cls.from_width(*space["nodes"].shape, n_predictions=n_predictions)
            except ValueError as error:
                problem = f"its nodes: {error}"
            else:
                if cls.WALL_RAYS in space.spaces:
                    layout = dataclasses.replace(layout, n_wall_rays=int(space[cls.WALL_RAYS].shape[0]))
                return layout
        raise ValueError(f"observation_space={space} is not a MultiCrowdNav observation: {problem}")


EGO_SIZE = ObservationLayout.EGO_SIZE


def node_feature_size(n_predictions: int, obstacles: bool = False) -> int:
    """Width of a node row: current plus predicted relative positions, then the label (3-way with obstacles)."""
    return ObservationLayout.for_scene(1, n_predictions, obstacles).node_size


def observation_space(max_observed: int, n_predictions: int, obstacles: bool = False) -> spaces.Dict:
    """The Dict space of one robot's observation (see the module docstring for the layout).

    :param max_observed: node slots for other nodes (``N = 1 + max_observed``)
    :param n_predictions: predicted positions per node ``K``
    :param obstacles: the layout of a scene with obstacles (obstacle nodes and the ``is_obstacle`` label)
    """
    return ObservationLayout.for_scene(1 + max_observed, n_predictions, obstacles).space()


class EntityArrays(NamedTuple):
    """What the observation kernel reads of a scene's entities, as one argument.

    From Python the kernels get a plain tuple in this order and name it inside (numba types a plain tuple faster
    than a NamedTuple; see :mod:`multicrowdnav.humans.agents`). The shapes are those of one scene of ``n``
    entities; :func:`_build_batch` takes them with a leading copy axis ``(n_copies, ...)`` but ``is_robot``.

    :param position: (n, 2) positions [m]
    :param predictions: (n, K, 2) predicted positions [m]
    :param is_robot: (n,) bool, the same in every copy
    :param sees: (n, n) bool visibility, ``[a, b]`` when ``a`` sees ``b``
    """

    position: np.ndarray
    predictions: np.ndarray
    is_robot: np.ndarray
    sees: np.ndarray


class ObstaclePoints(NamedTuple):
    """The obstacle points the robots sense (:class:`~multicrowdnav.sensing.ObstacleNodes`), as one argument
    (a plain tuple in this order from Python, as :class:`EntityArrays`); a leading copy axis in :func:`_build_batch`.

    :param points: (n_robots, P, 2) obstacle points [m]; robot ``r``'s first ``count[r]`` are filled
    :param count: (n_robots,) int64, how many points each robot senses
    """

    points: np.ndarray
    count: np.ndarray


class ObservationArrays(NamedTuple):
    """The arrays the observation kernel fills (zeroed by the caller), as one argument (a plain tuple in this
    order from Python, as :class:`EntityArrays`); ``m`` rows, one per robot observed.

    :param nodes: (m, N, F) float32 node rows (the module docstring's layout)
    :param node_mask: (m, N) float32, 1 on filled slots
    :param visibility: (m, N, N) float32 visibility among the slots
    :param slot_entity: (m, N) int64, the node in each slot: entity ``k < n``, obstacle point ``p`` as ``n + p``,
        -1 on padding
    :param n_unobserved: (m,) int64 entities seen but left out of the slots (obstacle points not counted)
    """

    nodes: np.ndarray
    node_mask: np.ndarray
    visibility: np.ndarray
    slot_entity: np.ndarray
    n_unobserved: np.ndarray


@numba.njit(cache=True)
def _build(
    robots: np.ndarray,
    entities: EntityArrays,
    obstacles: ObstaclePoints | None,
    out: ObservationArrays,
    columns: NodeColumns,
) -> None:
    """Fill the observations of ``robots`` (one row of ``out`` each) in the layout whose columns ``columns`` says
    (:attr:`ObservationLayout.columns`).

    With ``obstacles`` the robots' obstacle points are nodes too (the module docstring's layout with obstacles);
    with None numba compiles the kernel without them (the ``obstacles is None`` tests resolved at compile time),
    the layout of a scene without obstacles.

    :param robots: (m,) int64 entity index of each row's robot
    :param entities: the scene's entities, a plain tuple in :class:`EntityArrays`' order
    :param obstacles: the rows' obstacle points, a plain tuple in :class:`ObstaclePoints`' order, or None
    :param out: the outputs, a plain tuple in :class:`ObservationArrays`' order
    :param columns: the layout's node columns
    """
    position, predictions, is_robot, sees = entities
    nodes, node_mask, visibility, slot_entity, n_unobserved = out
    n = position.shape[0]
    n_slots = nodes.shape[1]
    n_pred = predictions.shape[1]
    x0 = columns.trajectory_start  # step m's (x, y) is in columns x0 + 2 m, x0 + 2 m + 1
    n_candidates = n
    if obstacles is not None:
        points, count = obstacles
        n_candidates += points.shape[1]
    dist_sq = np.empty(n_candidates)
    for r in range(robots.shape[0]):
        j = robots[r]
        px = position[j, 0]
        py = position[j, 1]
        # entities seen by j (other than j), then j's obstacle points, ordered by distance to the node
        n_seen = 0
        for k in range(n):
            if k != j and sees[j, k]:
                dx = position[k, 0] - px
                dy = position[k, 1] - py
                dist_sq[k] = dx * dx + dy * dy
                n_seen += 1
            else:
                dist_sq[k] = np.inf
        n_points = 0
        if obstacles is not None:
            n_points = count[r]
            for p in range(points.shape[1]):
                if p < n_points:
                    dx = points[r, p, 0] - px
                    dy = points[r, p, 1] - py
                    dist_sq[n + p] = dx * dx + dy * dy
                else:
                    dist_sq[n + p] = np.inf
        order = np.argsort(dist_sq, kind="mergesort")  # stable: ties keep entities first, in order
        n_fit = min(n_seen + n_points, n_slots - 1)
        slot_entity[r, :] = -1
        slot_entity[r, 0] = j
        n_kept = 0  # entities among the slots
        for s in range(n_fit):
            slot_entity[r, s + 1] = order[s]
            if order[s] < n:
                n_kept += 1
        n_unobserved[r] = n_seen - n_kept  # obstacle points that do not fit are not counted
        for s in range(n_fit + 1):
            e = slot_entity[r, s]
            node_mask[r, s] = 1.0
            if obstacles is not None:
                if e >= n:  # an obstacle point: static, seen by j (slot 0), seeing only itself
                    qx = points[r, e - n, 0] - px
                    qy = points[r, e - n, 1] - py
                    for m in range(n_pred + 1):
                        nodes[r, s, x0 + 2 * m] = qx
                        nodes[r, s, x0 + 2 * m + 1] = qy
                    nodes[r, s, columns.is_obstacle] = 1.0
                    visibility[r, s, s] = 1.0
                    visibility[r, 0, s] = 1.0
                    continue
            nodes[r, s, x0] = position[e, 0] - px
            nodes[r, s, x0 + 1] = position[e, 1] - py
            for m in range(n_pred):
                nodes[r, s, x0 + 2 * (m + 1)] = predictions[e, m, 0] - px
                nodes[r, s, x0 + 2 * (m + 1) + 1] = predictions[e, m, 1] - py
            if is_robot[e]:
                nodes[r, s, columns.is_robot] = 1.0
            else:
                nodes[r, s, columns.is_human] = 1.0
            for t in range(n_fit + 1):
                f = slot_entity[r, t]
                if f < n and sees[e, f]:
                    visibility[r, s, t] = 1.0


def build_batch_observations(
    position: np.ndarray,
    velocity: np.ndarray,
    goal: np.ndarray,
    heading: np.ndarray,
    radius: np.ndarray,
    v_pref: np.ndarray,
    predictions: np.ndarray,
    is_robot: np.ndarray,
    sees: np.ndarray,
    n_robots: int,
    max_observed: int,
    obstacle_points: np.ndarray | None = None,
    obstacle_count: np.ndarray | None = None,
    wall_rays: np.ndarray | None = None,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Observations of every robot of many copies: rows ``c * n_robots + j``.

    :param position: (n_copies, n, 2) positions [m]; robots are entities ``0 .. n_robots - 1``
    :param velocity: (n_copies, n, 2) velocities [m/s]
    :param goal: (n_copies, n, 2) goals [m]
    :param heading: (n_copies, n) headings [rad]
    :param radius: (n_copies, n) radii [m]
    :param v_pref: (n_copies, n) preferred speeds [m/s]
    :param predictions: (n_copies, n, K, 2) predicted positions [m]
    :param is_robot: (n,) bool, the same in every copy
    :param sees: (n_copies, n, n) bool visibility
    :param n_robots: robots per copy
    :param max_observed: number of slots for other nodes
    :param obstacle_points: None in a scene without obstacles; with obstacles, the (n_copies, n_robots, P, 2)
        obstacle points each robot senses [m] (:class:`~multicrowdnav.sensing.ObstacleNodes`), which become
        obstacle nodes in the layout with three labels
    :param obstacle_count: (n_copies, n_robots) int64, how many of ``obstacle_points`` each robot senses (with
        ``obstacle_points``)
    :param wall_rays: None (no ``wall_rays`` key), or the (n_copies, n_robots, n_rays) float32 range profiles of
        the robots (:func:`~multicrowdnav.sensing.wall_rays`), the ``wall_rays`` key
    :return: ``(obs, n_unobserved)``: a dict of float32 arrays with a leading (m,) = (n_copies * n_robots,)
        robot axis (``ego`` (m, 9), ``nodes`` (m, N, F), ``node_mask`` (m, N), ``visibility`` (m, N, N)), and
        the (m,) number of seen entities (not obstacle points) that did not fit in the slots
    """
    n_copies = position.shape[0]
    m = n_copies * n_robots
    n_slots = 1 + max_observed
    with_obstacles = obstacle_points is not None
    layout = ObservationLayout.for_scene(n_slots, predictions.shape[2], obstacles=with_obstacles)
    nodes = np.zeros((m, n_slots, layout.node_size), dtype=np.float32)
    node_mask = np.zeros((m, n_slots), dtype=np.float32)
    visibility = np.zeros((m, n_slots, n_slots), dtype=np.float32)
    slot_entity = np.empty((m, n_slots), dtype=np.int64)
    n_unobserved = np.zeros(m, dtype=np.int64)
    points = None
    if with_obstacles:
        if obstacle_count is None:
            raise ValueError("obstacle_points needs obstacle_count, the number of points each robot senses")
        points = (obstacle_points, obstacle_count)  # ObstaclePoints' order
    # plain tuples in EntityArrays' and ObservationArrays' order
    _build_batch(n_robots, (position, predictions, is_robot, sees), points,
                 (nodes, node_mask, visibility, slot_entity, n_unobserved), layout.columns)
    robots = slice(0, n_robots)
    ego = np.empty((n_copies, n_robots, EGO_SIZE), dtype=np.float32)
    ego[..., layout.EGO_POSITION] = position[:, robots]
    ego[..., layout.EGO_VELOCITY] = velocity[:, robots]
    ego[..., layout.EGO_GOAL] = goal[:, robots] - position[:, robots]
    ego[..., layout.EGO_HEADING] = heading[:, robots]
    ego[..., layout.EGO_RADIUS] = radius[:, robots]
    ego[..., layout.EGO_V_PREF] = v_pref[:, robots]
    obs = {"ego": ego.reshape(m, EGO_SIZE), "nodes": nodes, "node_mask": node_mask, "visibility": visibility}
    if wall_rays is not None:
        obs[ObservationLayout.WALL_RAYS] = np.ascontiguousarray(wall_rays, dtype=np.float32).reshape(m, -1)
    return obs, n_unobserved


@numba.njit(cache=True)
def _build_batch(
    n_robots: int,
    entities: EntityArrays,
    obstacles: ObstaclePoints | None,
    out: ObservationArrays,
    columns: NodeColumns,
) -> None:
    """:func:`_build` for the robots ``0 .. n_robots - 1`` of every copy: the arrays of ``entities`` (but
    ``is_robot``) and ``obstacles`` have a leading copy axis, ``out`` has rows ``c * n_robots + j``."""
    position, predictions, is_robot, sees = entities
    nodes, node_mask, visibility, slot_entity, n_unobserved = out
    robots = np.arange(n_robots)
    for c in range(position.shape[0]):
        rows = slice(c * n_robots, (c + 1) * n_robots)
        scene = (position[c], predictions[c], is_robot, sees[c])
        rows_out = (nodes[rows], node_mask[rows], visibility[rows], slot_entity[rows], n_unobserved[rows])
        # an if statement, not an if expression: numba resolves only the statement at compile time (the
        # expression would make the points an optional, tested at run time in the kernel)
        if obstacles is None:
            _build(robots, scene, None, rows_out, columns)
        else:
            _build(robots, scene, (obstacles[0][c], obstacles[1][c]), rows_out, columns)


@functools.lru_cache(maxsize=64)
def _node_columns(n_predictions: int, label_names: tuple[str, ...]) -> NodeColumns:
    """:attr:`ObservationLayout.columns` (cached: hot Python paths read it per robot and step)."""
    stop = 2 * (n_predictions + 1)
    label = {name: stop + i for i, name in enumerate(label_names)}
    return NodeColumns(
        trajectory_start=0, trajectory_stop=stop, label_start=stop, label_stop=stop + len(label_names),
        is_robot=label["is_robot"], is_human=label["is_human"], is_obstacle=label.get("is_obstacle", -1),
    )


@functools.lru_cache(maxsize=256)
def _layout_from_width(cls: type[ObservationLayout], n_nodes: int, width: int,
                       n_predictions: int | None) -> ObservationLayout:
    """:meth:`ObservationLayout.from_width` on integers (errors are raised, not cached)."""
    if n_predictions is not None:
        n_labels = width - 2 * (int(n_predictions) + 1)
        if n_labels not in cls.LABEL_COUNTS:
            k = int(n_predictions)
            raise ValueError(
                f"width={width} is not a node width with n_predictions={k}; allowed: {2 * (k + 1) + 2} "
                f"(labels {list(LABELS_WITHOUT_OBSTACLES)}) or {2 * (k + 1) + 3} "
                f"(labels {list(LABELS_WITH_OBSTACLES)})"
            )
    else:
        n_labels = 2 + width % 2
        if width < 2 + n_labels:  # at least the current position (K = 0)
            raise ValueError(
                f"width={width} is not a node width; allowed: 2 (K + 1) + 2, an even width >= 4 (labels "
                f"{list(LABELS_WITHOUT_OBSTACLES)}), or 2 (K + 1) + 3, an odd width >= 5 (labels "
                f"{list(LABELS_WITH_OBSTACLES)}), for K >= 0 predictions"
            )
    labels = LABELS_WITH_OBSTACLES if n_labels == 3 else LABELS_WITHOUT_OBSTACLES
    return cls(n_nodes=int(n_nodes), n_predictions=(width - n_labels) // 2 - 1, label_names=labels)
