"""Controllers for evaluation and rendering: trained SB3 models and built-in robot controllers."""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

# the adapters live beside the observation layout; imported here under their old names for existing callers
from multicrowdnav.adapters import add_obstacle_label, drop_obstacle_nodes, robots_as_humans
from multicrowdnav.config import MultiCrowdNavConfig, RobotConfig
from multicrowdnav.controllers import goal_seeking_action
from multicrowdnav.kinematics import unicycle_command
from multicrowdnav.observation import ObservationLayout

from ..baselines.classical import ORCARobotController, SocialForceRobotController, split_rows
from ..baselines.oracle import OracleController
from ..policies.invariant import BatchInvariantMode, batch_invariant
from .shield import check_shield, shielded


def normalization_path(model_path: str | Path) -> Path:
    """The VecNormalize statistics saved with a model: in a folder with a model card, the one the card lists
    (``vecnormalize.pkl``: a stray file beside a shipped model is never picked); elsewhere ``best_vecnormalize.pkl``
    for ``best_model.zip``, ``model_<N>_steps_vecnormalize.pkl`` for the checkpoint ``model_<N>_steps.zip`` (when
    the run wrote one), else the ``vecnormalize.pkl`` beside it. The path may not exist (a model trained without
    normalisation; :func:`~sb3_multisoc.run.integrity.model_statistics` says whether that is allowed)."""
    from ..run.integrity import statistics_path

    return statistics_path(model_path)


class ModelController:
    """Deterministic actions of a trained SB3 model (recurrent or not), one hidden state per robot.

    Observations are put in the layout of the model's observation space when the two differ only in the obstacle
    label: a model trained without obstacles gets the observations of a scene with obstacles without the obstacle
    nodes (:func:`~multicrowdnav.adapters.drop_obstacle_nodes`: it runs, but is blind to the walls, and a
    ``UserWarning`` says so once), and a model trained with obstacles gets those of a scene without them with an
    all-zero ``is_obstacle`` column (:func:`~multicrowdnav.adapters.add_obstacle_label`). A model trained with
    obstacles takes a scene's obstacles as they are.

    Robots' kinematics (:meth:`configure`): a model whose actions are holonomic velocities (a symmetric action
    space, the same bound on both axes: every shipped model) drives unicycle robots as the built-in controllers do,
    its velocity turned into the unicycle command that follows it (:func:`multicrowdnav.kinematics.unicycle_command`;
    a ``UserWarning`` says so once). A model trained on unicycle robots is refused on holonomic ones.

    Batch invariance: on a CPU the model's forward pass runs under
    :class:`~sb3_multisoc.policies.invariant.BatchInvariantMode`, so that a robot's action depends only on its own
    observation and recurrent state, never on which robots or episodes share the batch: the per-episode
    evaluation, the batched one (any batch size) and any number of workers give the same episodes.

    :param model: a loaded SB3 / sb3-contrib model
    :param deterministic: use the mean action (the paper's test protocol)
    :param normalizer: a ``VecNormalize`` whose observation statistics the model was trained with
    :param robots_as_humans: label the other robots as humans in the model's observations
        (:func:`~multicrowdnav.adapters.robots_as_humans`), e.g. for a model trained with a single robot
    :param batch_invariant: compute the forward pass batch-invariantly on a CPU (default); False: PyTorch's own
        kernels, whose rounding depends on the batch (a rare episode may then end otherwise in a batch of another
        size)
    """

    def __init__(self, model: Any, deterministic: bool = True, normalizer: Any = None,
                 robots_as_humans: bool = False, batch_invariant: bool = True) -> None:
        if not isinstance(robots_as_humans, bool):
            raise ValueError(f"robots_as_humans={robots_as_humans!r} must be True or False")
        if not isinstance(batch_invariant, bool):
            raise ValueError(f"batch_invariant={batch_invariant!r} must be True or False")
        self.batch_invariant = batch_invariant
        self._invariant_mode: BatchInvariantMode | None = None
        self.model = model
        self.deterministic = deterministic
        self.normalizer = normalizer
        self.robots_as_humans = robots_as_humans
        self._states: np.ndarray | tuple[np.ndarray, ...] | None = None
        self._started: dict[str, bool] = {}
        self._index: dict[str, int] = {}
        self.recurrent = hasattr(model.policy, "lstm_hidden_state_shape")
        space = getattr(model, "observation_space", None)
        #: the layout of the model's observations (None: unknown, observations go as they are); a saved model's
        #: space declares no labels, so it is read from the node width, checked
        self.model_layout: ObservationLayout | None = None
        if space is not None:
            self.model_layout = ObservationLayout.from_space(space)
        #: whether the model's observations have the obstacle label (None: unknown)
        self.model_obstacles: bool | None = None if self.model_layout is None else self.model_layout.has_obstacles
        self._warned = False
        self._warned_kinematics = False
        #: the env's unicycle robots that this holonomic model drives through unicycle_command (see
        #: :meth:`configure`); None: its actions go to the env as they are
        self.unicycle: RobotConfig | None = None
        #: the recurrent state of every row of :meth:`act_batch` (grown on demand)
        self._batch_states: tuple[np.ndarray, ...] | None = None

    @classmethod
    def from_path(cls, path: str | Path, deterministic: bool = True, device: str = "cpu",
                  robots_as_humans: bool = False) -> ModelController:
        """Load a ``.zip`` saved by RecurrentPPO (or PPO) onto ``device`` and wrap it, with the
        VecNormalize statistics saved with it (:func:`normalization_path`) when there are some.
        ``robots_as_humans``: as in the class.

        Both files are read as data (:mod:`sb3_multisoc.run.safe_load`). A model inside the package's
        ``pretrained/`` folder, by whatever path, is checked against its card's digests, with exactly the statistics
        the card lists; a copy elsewhere is not (``sb3-multisoc verify DIR`` checks one). A model whose statistics
        are missing is refused when its card, its run's ``config.yml`` or the ``.zip`` says it was trained with
        them, and runs unnormalised with a warning when nothing says
        (:func:`~sb3_multisoc.run.integrity.model_statistics`).

        :raises ValueError: for a refused file or missing statistics, naming the file
        """
        from ..run.integrity import model_statistics
        from ..run.safe_load import load_vec_normalize

        path = Path(path)
        stats = model_statistics(path, PRETRAINED_DIR)
        normalizer = None
        if stats is not None:
            normalizer = load_vec_normalize(stats)
            normalizer.training = False
        return cls(load_model(path, device), deterministic, normalizer, robots_as_humans=robots_as_humans)

    def configure(self, config: MultiCrowdNavConfig) -> None:
        """Match the model's actions to the env's robots (called by the evaluation before each episode).

        :param config: the env's config
        :raises ValueError: a model trained on unicycle robots, on holonomic ones; a model that reads another number
            of wall rays than the env's robots observe
        """
        space = getattr(self.model, "action_space", None)
        robot = config.robot
        self.unicycle = None
        model_rays = 0 if self.model_layout is None else self.model_layout.n_wall_rays
        if model_rays != robot.wall_rays:
            raise ValueError(
                f"the model reads {model_rays} wall rays (its observation space's wall_rays key), but this scene's "
                f"robots observe robot.wall_rays={robot.wall_rays}; evaluate it with robot.wall_rays={model_rays} "
                f"(--env-kwargs robot.wall_rays:{model_rays}, and the waypoint options it was trained with)"
            )
        if space is None or getattr(space, "shape", None) != (2,):
            return
        low, high = np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)
        holonomic = bool(np.array_equal(low, -high) and high[0] == high[1])
        if robot.kinematics == "holonomic":
            if not holonomic:
                raise ValueError(
                    f"the model's actions are unicycle commands (action space {space}: speed, rotation), but this "
                    f"scene's robots are holonomic (robot.kinematics='holonomic'); evaluate it with "
                    f"robot.kinematics='unicycle' (--env-kwargs robot.kinematics:unicycle)"
                )
            return
        unicycle_high = np.array([robot.v_pref, robot.max_rotation], dtype=np.float32).astype(np.float64)
        if not holonomic or np.array_equal(high, unicycle_high):
            return  # trained on unicycle robots (or indistinguishable from them): commands as they are
        self.unicycle = robot
        if not self._warned_kinematics:
            self._warned_kinematics = True
            warnings.warn(
                f"the model was trained on holonomic robots (action space {space}: velocities); this scene's robots "
                f"are unicycle (robot.kinematics='unicycle', max_rotation={robot.max_rotation}): each velocity it "
                "asks for becomes the unicycle command that follows it, as for the built-in controllers",
                UserWarning,
                stacklevel=2,
            )

    def _to_robots(self, actions: np.ndarray, ego: np.ndarray) -> np.ndarray:
        """(m, 2) model actions in the robots' convention: unicycle commands for :attr:`unicycle` robots."""
        actions = np.asarray(actions, dtype=np.float32).reshape(-1, 2)
        if self.unicycle is None:
            return actions
        heading = np.asarray(ego, dtype=np.float64).reshape(actions.shape[0], -1)[:, ObservationLayout.EGO_HEADING]
        return unicycle_command(actions, heading, self.unicycle.max_rotation).astype(np.float32)

    def reset(self, agents: Sequence[str]) -> None:
        self._index = {agent: i for i, agent in enumerate(agents)}
        self._started = dict.fromkeys(agents, True)
        if self.recurrent:
            n_layers, _, hidden = self.model.policy.lstm_hidden_state_shape
            zeros = np.zeros((n_layers, len(agents), hidden), dtype=np.float32)
            self._states = (zeros, zeros.copy())

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        agents = list(observations)
        batch = {key: np.stack([observations[a][key] for a in agents]) for key in observations[agents[0]]}
        ego = batch["ego"]
        batch = self._model_input(batch)
        rows = [self._index[a] for a in agents]
        starts = np.array([self._started[a] for a in agents], dtype=bool)
        actions = self._predict_rows(batch, self._states, rows, starts)
        for a in agents:
            self._started[a] = False
        actions = self._to_robots(actions, ego)
        return {a: actions[i] for i, a in enumerate(agents)}

    def act_batch(self, observations: Mapping[str, np.ndarray], rows: np.ndarray,
                  episode_starts: np.ndarray) -> np.ndarray:
        """The actions of the live robots of many episodes, in one forward pass of the model (the batched
        evaluation, :class:`~sb3_multisoc.evaluation.BatchController`).

        Each row keeps its own recurrent state between calls; ``episode_starts`` resets it (to zeros, as
        :meth:`reset` does). The observations go through :meth:`act`'s adaptation and normalisation, row by row
        the same; the actions differ from :meth:`act`'s only by the floating-point effects of a larger batch in
        the model's matrix products (with ``deterministic=False`` the samples also depend on the batch).

        :param observations: key -> (m, ...) arrays, one row per live robot
        :param rows: (m,) ids of the robots' slots (each keeps its recurrent state)
        :param episode_starts: (m,) bool, True on a robot's first step of its episode
        :return: (m, 2) float32 actions
        """
        rows = np.asarray(rows, dtype=np.int64)
        batch = self._model_input(dict(observations))
        starts = np.asarray(episode_starts, dtype=bool)
        if self.recurrent:
            need = int(rows.max()) + 1 if rows.size else 0
            if self._batch_states is None or self._batch_states[0].shape[1] < need:
                n_layers, _, hidden = self.model.policy.lstm_hidden_state_shape
                grown = []
                for i in range(2):
                    zeros = np.zeros((n_layers, max(need, 1), hidden), dtype=np.float32)
                    if self._batch_states is not None:
                        old = self._batch_states[i]
                        zeros[:, : old.shape[1]] = old
                    grown.append(zeros)
                self._batch_states = tuple(grown)
            for full in self._batch_states:
                full[:, rows[starts]] = 0.0
        actions = self._predict_rows(batch, self._batch_states, rows, starts)
        return self._to_robots(actions, observations["ego"])

    def _model_input(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The batch as the model reads it: in its layout (:meth:`_adapt`), then normalised with its statistics."""
        batch = self._adapt(batch)
        if self.normalizer is not None:
            batch = self.normalizer.normalize_obs(batch)
        return batch

    def _predict_rows(self, batch: dict[str, np.ndarray], states: tuple[np.ndarray, ...] | None,
                      rows: Sequence[int] | np.ndarray, starts: np.ndarray) -> np.ndarray:
        """:meth:`_predict`'s actions for ``batch``, whose row ``i`` is slot ``rows[i]`` of ``states`` (a recurrent
        model reads those slots' states and writes the new ones back; other models ignore ``states``).

        :param states: the recurrent states, each (n_layers, n_slots, hidden), updated in place
        :param starts: (m,) bool, True on a row's first step of its episode
        """
        if not self.recurrent:
            actions, _ = self._predict(batch)
            return actions
        assert states is not None
        state = tuple(full[:, rows] for full in states)
        actions, new_state = self._predict(batch, state=state, episode_start=starts)
        for full, part in zip(states, new_state, strict=True):
            full[:, rows] = part
        return actions

    def _predict(self, batch: dict[str, np.ndarray], **kwargs: Any) -> tuple[np.ndarray, Any]:
        """``model.predict``, batch-invariant where it applies (see the class docstring)."""
        if not self.batch_invariant or getattr(self.model, "device", None) is None or self.model.device.type != "cpu":
            return self.model.predict(batch, deterministic=self.deterministic, **kwargs)
        if self._invariant_mode is None:
            self._invariant_mode = BatchInvariantMode()
        with batch_invariant(self._invariant_mode):
            return self.model.predict(batch, deterministic=self.deterministic, **kwargs)

    def _adapt(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The batch in the model's layout (see the class docstring)."""
        if self.model_layout is None and not self.robots_as_humans:
            return batch
        nodes = np.asarray(batch["nodes"])
        if self.model_layout is None:
            layout = ObservationLayout.from_width(nodes.shape[1], nodes.shape[2])
        else:  # the batch must have the model's predictions: only its labels are read from the width
            try:
                layout = ObservationLayout.from_width(nodes.shape[1], nodes.shape[2], self.model_layout.n_predictions)
            except ValueError as error:
                raise ValueError(f"the observations do not fit the layout of the model, {self.model_layout}: "
                                 f"{error}") from None
        if self.robots_as_humans:
            batch = robots_as_humans(batch, layout)
        if self.model_layout is None or layout.has_obstacles == self.model_layout.has_obstacles:
            return batch
        if self.model_layout.has_obstacles:
            return add_obstacle_label(batch, layout)
        if not self._warned:
            self._warned = True
            warnings.warn(
                "the model was trained without obstacles and does not see them: its observations of this scene "
                "with obstacles are given without the obstacle nodes (it is blind to the walls)",
                UserWarning,
                stacklevel=3,
            )
        return drop_obstacle_nodes(batch, layout)


class GoalSeekingController:
    """Straight to the goal at v_pref, ignoring everyone (a lower bound for any planner).

    Unicycle robots turn towards the goal and drive as :func:`multicrowdnav.controllers.robot_action` says.

    :param time_step: the env's step dt [s] (``config.time_step``), within which it does not overshoot the goal
    """

    def __init__(self, time_step: float = 0.25) -> None:
        self.time_step = time_step
        #: the env's robot config (from :meth:`configure`); None acts with holonomic velocities
        self.robot: RobotConfig | None = None

    def configure(self, config: MultiCrowdNavConfig) -> None:
        """Take the env's time step and robot kinematics (called by the evaluation before each episode)."""
        self.time_step = config.time_step
        self.robot = config.robot

    def reset(self, agents: Sequence[str]) -> None:
        pass

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        return {agent: goal_seeking_action(obs, self.time_step, self.robot) for agent, obs in observations.items()}

    def act_batch(self, observations: Mapping[str, np.ndarray], rows: np.ndarray,
                  episode_starts: np.ndarray) -> np.ndarray:
        """:meth:`act` for ``m`` robots of several episodes, row by row (the batched evaluation): (m, 2) float32."""
        return np.stack([goal_seeking_action(obs, self.time_step, self.robot) for obs in split_rows(observations)])


#: built-in controllers usable wherever a model path is (``sb3-multisoc evaluate goal ...``)
BUILTIN_CONTROLLERS: dict[str, Callable[[], Any]] = {
    "goal": GoalSeekingController,
    "orca": ORCARobotController,
    "orca-full": functools.partial(ORCARobotController, responsibility=1.0),
    "sf": SocialForceRobotController,
    # privileged: reads the humans' future from the simulator (a cell's limit, never a policy); per-episode path
    "oracle": OracleController,
}


def resolve_device(device: str = "auto") -> str:
    """Check a ``--device`` value (SB3's convention: ``auto`` is ``cuda`` when available, else ``cpu``).

    :param device: ``auto``, ``cpu``, ``cuda`` or ``cuda:N``
    :return: the device to use
    :raises ValueError: for another value, or a CUDA device that this machine does not have
    """
    import torch as th

    if device == "auto":
        return "cuda" if th.cuda.is_available() else "cpu"
    try:
        parsed = th.device(device)
    except (RuntimeError, TypeError) as error:
        raise ValueError(f"device={device!r} is not a device; allowed: auto, cpu, cuda, cuda:N") from error
    if parsed.type not in ("cpu", "cuda"):
        raise ValueError(f"device={device!r} is not supported; allowed: auto, cpu, cuda, cuda:N")
    if parsed.type == "cuda":
        if not th.cuda.is_available():
            raise ValueError(f"device={device!r}: this machine has no CUDA device (use auto or cpu)")
        if parsed.index is not None and parsed.index >= th.cuda.device_count():
            raise ValueError(f"device={device!r}: there are {th.cuda.device_count()} CUDA devices")
    return str(parsed)


def check_model_file(path: str | Path) -> str:
    """Check that ``path`` is a readable SB3 ``.zip`` (without loading it) and return its ``data`` entry.

    :raises ValueError: when the file is missing, truncated or not an SB3 model
    """
    import zipfile

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model={str(path)!r} does not exist")
    from ..run.safe_load import MAX_ZIP_BYTES

    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            total = sum(info.file_size for info in archive.infolist())
            if total > MAX_ZIP_BYTES:  # before inflating anything
                raise ValueError(f"model={str(path)!r}: its members inflate to {total} bytes, more than the "
                                 f"{MAX_ZIP_BYTES} a model file may")
            data = archive.read("data").decode() if "data" in names else ""
    except (zipfile.BadZipFile, OSError, UnicodeDecodeError, EOFError, NotImplementedError) as error:
        raise ValueError(f"model={str(path)!r} is not a readable SB3 .zip file ({error})") from error
    if "policy.pth" not in names or not data:
        raise ValueError(f"model={str(path)!r} is a zip file but not an SB3 model (no data/policy.pth)")
    return data


def load_model(path: str | Path, device: str = "cpu") -> Any:
    """Load an SB3 ``.zip`` onto ``device``; the algorithm is read from the file (RecurrentPPO or PPO). A model
    trained on either device loads on either.

    The file is read as data (:func:`~sb3_multisoc.run.safe_load.load_sb3_zip`: SB3's cloudpickled items through
    a restricted unpickler, no code runs); a file inside the package's ``pretrained/`` folder must match its card's
    digest. A schedule that the file saved as code (``lin_3e-4`` before schedules were data) is not loaded: the
    model predicts, and refuses to train (:class:`~sb3_multisoc.run.safe_load.NotLoadedSchedule`).

    :raises ValueError: when the file is missing, truncated, not an SB3 model, or refused (naming the item and the
        global), or for a bad device
    """
    device = resolve_device(device)
    path = Path(path)
    data = check_model_file(path)
    import sb3_multisoc  # noqa: F401  (registers the policies)

    if "Recurrent" in data or "MultiSoc" in data or "AttnGraph" in data:
        from sb3_contrib import RecurrentPPO

        algo: Any = RecurrentPPO
    else:
        from stable_baselines3 import PPO

        algo = PPO
    from ..run.integrity import RefusedFile
    from ..run.safe_load import load_sb3_zip

    try:
        return load_sb3_zip(algo, path, optional_schedules=True, device=device)
    except RefusedFile:
        raise
    except Exception as error:  # noqa: BLE001 - a corrupt archive can fail in many ways inside SB3/torch
        raise ValueError(f"model={str(path)!r} could not be loaded: {type(error).__name__}: {error}") from error


#: the models shipped with the package, one folder each: ``pretrained/<name>/<name>.zip`` beside its
#: ``vecnormalize.pkl`` and model card (``README.md``)
PRETRAINED_DIR = Path(__file__).resolve().parents[1] / "pretrained"


def shipped_models() -> dict[str, Path]:
    """The shipped models by name (``multisoc_r1h20``, ...) and the path of each ``.zip``."""
    if not PRETRAINED_DIR.is_dir():
        return {}
    return {
        folder.name: folder / f"{folder.name}.zip"
        for folder in sorted(PRETRAINED_DIR.iterdir())
        if (folder / f"{folder.name}.zip").is_file()
    }


def make_controller_factory(model: str | Path, device: str = "cpu", robots_as_humans: bool = False,
                            shield: str | None = None, shield_responsibility: float = 1.0) -> Callable[[], Any]:
    """A picklable factory: the name of a built-in controller or of a shipped model, or a path to a ``.zip``
    (loaded onto ``device``; ``robots_as_humans``: see :class:`ModelController`, models only).

    ``shield="orca"`` wraps every controller it makes in the ORCA safety shield
    (:class:`~sb3_multisoc.evaluation.shield.ShieldedController`), which takes the share ``shield_responsibility``
    (in [0, 1], default 1: all) of the avoidance; ``shield=None`` (the default) makes the controller itself.
    """
    shield, share = check_shield(shield, shield_responsibility)
    inner = _inner_factory(model, device, robots_as_humans)
    if shield is None:
        return inner
    return functools.partial(shielded, inner, shield=shield, responsibility=share)


def _inner_factory(model: str | Path, device: str, robots_as_humans: bool) -> Callable[[], Any]:
    """:func:`make_controller_factory` without the shield."""
    name = str(model)
    if not isinstance(robots_as_humans, bool):
        raise ValueError(f"robots_as_humans={robots_as_humans!r} must be True or False")
    if name in BUILTIN_CONTROLLERS:
        if robots_as_humans:
            raise ValueError(f"robots_as_humans=True applies to trained models, not to the built-in controller "
                             f"{name!r}")
        return BUILTIN_CONTROLLERS[name]
    options = {"device": resolve_device(device), "robots_as_humans": robots_as_humans}
    shipped = shipped_models()
    from ..run.integrity import check_shipped, model_statistics

    if name in shipped:
        # a shipped model must match its card's digests, with exactly the files it lists (also checked on load)
        check_shipped(shipped[name])
        return functools.partial(ModelController.from_path, str(shipped[name]), **options)
    if name.endswith(".zip") or Path(name).exists():
        if Path(name).is_file():  # refuse here, before any episode, what from_path would refuse
            model_statistics(name, PRETRAINED_DIR)
        return functools.partial(ModelController.from_path, name, **options)
    raise ValueError(
        f"model={name!r} is neither a .zip file, a shipped model ({sorted(shipped)}) nor a built-in controller "
        f"({sorted(BUILTIN_CONTROLLERS)})"
    )
