"""Which files a model loads, and whether they are the ones shipped: SHA-256 digests from the model cards, one
statistics file per model, and whether a model needs its statistics.

Each model card (``README.md`` beside the model) lists every shipped file with its SHA-256 in a table row
``| `name` | `digest` |``. A model folder with a card loads only the files its card lists: the ``.zip`` and, when
the card lists one, its VecNormalize statistics (``vecnormalize.pkl``); a pickle or ``.zip`` beside them that the
card does not list is refused (:func:`check_shipped`) and reported by ``sb3-multisoc verify``
(:func:`verify_folder`). A model is checked against its card when it is loaded by name (``evaluate``,
``render``, ``demo``) and whenever its path lies inside the installed package's ``pretrained/`` folder
(:func:`check_package_file`); a copy elsewhere is not checked (``sb3-multisoc verify DIR`` checks one).

Model files are read as data (:mod:`sb3_multisoc.run.safe_load`): a changed file cannot run code, but it can still
hold another network or other statistics, which is what the digests are for.

A model whose statistics are missing is refused when its files say it was trained with them (its card lists them,
its run's ``config.yml`` has ``normalize``, or the ``.zip`` records a VecNormalize env), and runs with a warning
when nothing says (:func:`model_statistics`).
"""

from __future__ import annotations

import hashlib
import json
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

_ROW = re.compile(r"^\| `([^`]+)` \| `([0-9a-f]{64})` \|$", flags=re.M)

#: the installed package's shipped models (``sb3_multisoc/pretrained``): a file under it is checked when loaded
PACKAGE_MODELS = Path(__file__).resolve().parents[1] / "pretrained"

#: file kinds that a model load may read (a model, statistics, tensors): one in a card's folder must be listed
LOADABLE_SUFFIXES = (".zip", ".pkl", ".pickle", ".pt", ".pth", ".npz")

class RefusedFile(ValueError):
    """A model file (or its statistics) that is not loaded: changed, not listed in its card, missing, or holding
    something that model files may not hold. The message names the file."""


#: model paths already warned about (unknown normalisation): once each per process
_WARNED: set[str] = set()


def card_digests(folder: str | Path) -> dict[str, str]:
    """``{file name: SHA-256}`` as the folder's card (``README.md``) lists them (empty without a card)."""
    card = Path(folder) / "README.md"
    if not card.is_file():
        return {}
    return dict(_ROW.findall(card.read_text()))


def sha256(path: str | Path) -> str:
    """The SHA-256 of a file, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def unlisted_files(folder: str | Path, digests: dict[str, str] | None = None) -> list[Path]:
    """The model, statistics and tensor files (:data:`LOADABLE_SUFFIXES`) in ``folder`` that its card does not
    list."""
    folder = Path(folder)
    digests = card_digests(folder) if digests is None else digests
    return sorted(p for p in folder.iterdir()
                  if p.is_file() and p.suffix.lower() in LOADABLE_SUFFIXES and p.name not in digests)


def verify_folder(folder: str | Path) -> list[str]:
    """Check every file a model folder's card lists, and that it holds no model or pickle the card does not list;
    return the problems (empty: all match).

    :raises ValueError: when the folder has no card or the card lists no digest
    """
    folder = Path(folder)
    digests = card_digests(folder)
    if not digests:
        raise ValueError(f"{folder}: no model card with SHA-256 digests (README.md rows | `file` | `sha256` |)")
    problems = []
    for name, expected in sorted(digests.items()):
        path = folder / name
        if not path.is_file():
            problems.append(f"{path}: listed in the card but missing")
        elif sha256(path) != expected:
            problems.append(f"{path}: SHA-256 {sha256(path)} does not match the card's {expected}")
    problems += [f"{path}: not listed in the card (a model or pickle that loading could read; remove it)"
                 for path in unlisted_files(folder, digests)]
    return problems


def _statistics_names(model_path: Path) -> list[str]:
    """The names of the statistics saved with a model, in the order they are looked for."""
    if model_path.stem == "best_model":
        return ["best_vecnormalize.pkl"]
    return [f"{model_path.stem}_vecnormalize.pkl", "vecnormalize.pkl"]


def statistics_path(model_path: str | Path) -> Path:
    """The VecNormalize statistics saved with a model (they may not exist: a model trained without them).

    In a folder with a model card, the statistics file that the card lists (``vecnormalize.pkl``); elsewhere
    ``best_vecnormalize.pkl`` for ``best_model.zip``, ``model_<N>_steps_vecnormalize.pkl`` for the checkpoint
    ``model_<N>_steps.zip`` when the run wrote one, else the ``vecnormalize.pkl`` beside the model.
    """
    path = Path(model_path)
    names = _statistics_names(path)
    digests = card_digests(path.parent)
    if digests:  # only what the card lists: a stray file beside a shipped model is never loaded
        return path.parent / next((name for name in names if name in digests), names[-1])
    if path.stem == "best_model":
        return path.parent / names[0]
    own = path.parent / names[0]
    return own if own.is_file() else path.parent / names[-1]


def _check_digest(file: Path, card: Path, digests: dict[str, str]) -> None:
    """Refuse ``file`` unless its SHA-256 is the one ``card`` (its folder's model card, read as ``digests``) lists."""
    if sha256(file) != digests[file.name]:
        raise RefusedFile(f"{file} does not match the SHA-256 in its model card ({card}): refusing to load it (the "
                         "file was changed or damaged; reinstall the package)")


def _check_nothing_unlisted(path: Path, card: Path, digests: dict[str, str]) -> None:
    """Refuse to load ``path`` beside a model or pickle that its folder's card (read as ``digests``) does not list."""
    extra = unlisted_files(path.parent, digests)
    if extra:
        raise RefusedFile(f"{extra[0]}: not listed in the model card ({card}); refusing to load {path.name} beside a "
                         "model or pickle that its card does not list (remove it)")


def check_shipped(model_path: str | Path) -> Path | None:
    """Refuse a model of a folder with a card unless the ``.zip`` and the statistics the card lists match it and
    the folder holds no other model or pickle; return the statistics to load (None: the card lists none).

    :raises ValueError: naming the file that does not match, is missing or is not listed
    """
    path = Path(model_path)
    card = path.parent / "README.md"
    digests = card_digests(path.parent)
    expected = digests.get(path.name)
    if expected is None:
        raise RefusedFile(f"{path}: its model card ({card}) lists no SHA-256 for it; refusing to load it unchecked")
    stats_name = next((name for name in _statistics_names(path) if name in digests), None)
    for candidate in [path] + ([path.parent / stats_name] if stats_name else []):
        if not candidate.is_file():
            raise RefusedFile(f"{candidate}: listed in the model card ({card}) but missing: refusing to load "
                             f"{path.name} without it (reinstall the package)")
        _check_digest(candidate, card, digests)
    _check_nothing_unlisted(path, card, digests)
    return path.parent / stats_name if stats_name else None


def inside(path: str | Path, root: str | Path) -> bool:
    """Whether ``path`` (resolved) lies under ``root``."""
    return Path(root).resolve() in Path(path).resolve().parents


def check_package_file(path: str | Path, root: str | Path | None = None) -> None:
    """Refuse a file inside the installed package's ``pretrained/`` (``root``) that its folder's card does not list
    with the same SHA-256, or that lies beside a model or pickle the card does not list; a file elsewhere is not
    checked.

    :raises ValueError: naming the file
    """
    path = Path(path)
    if not inside(path, PACKAGE_MODELS if root is None else root):
        return
    card = path.parent / "README.md"
    digests = card_digests(path.parent)
    if path.name not in digests:
        raise RefusedFile(f"{path}: inside the package's shipped models but not listed in {card}; refusing to load it")
    _check_digest(path, card, digests)
    _check_nothing_unlisted(path, card, digests)


def _normalize_setting(value: Any) -> bool:
    """Whether a zoo ``normalize`` setting normalises observations."""
    if isinstance(value, dict):
        return bool(value.get("norm_obs", True))
    return bool(value)


def needs_normalization(model_path: str | Path) -> tuple[bool | None, str]:
    """Whether a model was trained with observation normalisation, and what says so.

    Read, in order, from the model card beside it (it lists statistics), its run's settings (``config.yml`` beside
    it, or the run's for a checkpoint or a resumable state; ``training_config.yml`` /
    ``<stem>_training_config.yml`` beside a shipped model) and the ``.zip`` itself (SB3 saves
    ``_last_original_obs`` only when the model was trained in a VecNormalize env).

    :return: ``(True/False, why)``, or ``(None, why not)`` when nothing says
    """
    import yaml

    path = Path(model_path)
    digests = card_digests(path.parent)
    listed = [name for name in _statistics_names(path) if name in digests]
    if listed:
        return True, f"its model card {path.parent / 'README.md'} lists {listed[0]}"
    configs = [path.parent / "config.yml", path.parent / f"{path.stem}_training_config.yml",
               path.parent / "training_config.yml"]
    if path.parent.name in ("checkpoints", "resume"):
        configs.append(path.parent.parent / "config.yml")
    for config in configs:
        if not config.is_file():
            continue
        try:
            settings = yaml.safe_load(config.read_text())
        except (yaml.YAMLError, OSError, UnicodeDecodeError, RecursionError):
            continue
        if isinstance(settings, dict):
            value = settings.get("normalize", False)
            return _normalize_setting(value), f"its run's {config} has normalize: {value!r}"
    try:
        with zipfile.ZipFile(path) as archive:
            info = archive.getinfo("data")
            if info.file_size > 1 << 30:
                raise ValueError("too large")
            data = json.loads(archive.read(info).decode())
    except (zipfile.BadZipFile, OSError, KeyError, ValueError, UnicodeDecodeError, RecursionError):
        return None, f"{path} is not a readable SB3 .zip"
    if isinstance(data, dict) and data.get("_last_original_obs") is not None:
        return True, f"{path} was trained in a VecNormalize env (it saved _last_original_obs)"
    if isinstance(data, dict) and data.get("_last_obs") is not None:
        return False, f"{path} was trained without VecNormalize (it saved _last_obs, no _last_original_obs)"
    return None, "no model card, run config.yml or training record in the .zip says"


def model_statistics(model_path: str | Path, root: str | Path | None = None) -> Path | None:
    """The VecNormalize statistics to load with a model (None: none), after the checks of its files.

    A model inside the package's ``pretrained/`` (``root``) is checked against its card (:func:`check_shipped`).
    Elsewhere (a run's model, a copy), :func:`statistics_path`; when that file is missing, the model is refused if
    :func:`needs_normalization` says it was trained with statistics, and runs unnormalised with a ``UserWarning``
    (once per model) when nothing says.

    :raises ValueError: naming the file that is refused, or the statistics that are missing
    """
    path = Path(model_path)
    if inside(path, PACKAGE_MODELS if root is None else root):
        return check_shipped(path)
    stats = statistics_path(path)
    if stats.is_file():
        return stats
    needed, why = needs_normalization(path)
    if needed:
        raise RefusedFile(f"{path}: trained with observation normalisation ({why}), but its statistics {stats} are "
                         "missing: refusing to run it unnormalised (put the run's statistics file there)")
    # a file that is not a zip fails to load with its own error: no warning for it
    if needed is None and zipfile.is_zipfile(path) and str(path.resolve()) not in _WARNED:
        _WARNED.add(str(path.resolve()))
        warnings.warn(f"{path}: no statistics {stats.name} beside it and it is unknown whether it was trained with "
                      f"observation normalisation ({why}): it runs unnormalised", UserWarning, stacklevel=3)
    return None
