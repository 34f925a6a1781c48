"""SHA-256 digests of shipped model folders: read from their cards, checked before a shipped model is loaded.

Each model card (``README.md`` beside the model) lists every shipped file with its SHA-256 in a table row
``| `name` | `digest` |``. Loading a model runs code from it (an SB3 ``.zip`` holds cloudpickled objects,
``vecnormalize.pkl`` is a pickle), so a shipped model is checked against its card before it is loaded by name
(``evaluate``, ``render``, ``demo``, ``train -i <name>``) and a file that does not match is refused.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

_ROW = re.compile(r"^\| `([^`]+)` \| `([0-9a-f]{64})` \|$", flags=re.M)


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


def verify_folder(folder: str | Path) -> list[str]:
    """Check every file a model folder's card lists; return the problems (empty: all match).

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
    return problems


def check_shipped(model_path: str | Path) -> None:
    """Refuse a shipped model whose loaded files (the ``.zip`` and its VecNormalize statistics) do not match its
    card.

    :raises ValueError: naming the file that does not match
    """
    path = Path(model_path)
    digests = card_digests(path.parent)
    for candidate in (path, path.parent / "vecnormalize.pkl"):
        expected = digests.get(candidate.name)
        if candidate.is_file() and expected is not None and sha256(candidate) != expected:
            raise ValueError(f"{candidate} does not match the SHA-256 in its model card ({path.parent / 'README.md'}):"
                             " refusing to load it (the file was changed or damaged; reinstall the package)")
        if candidate.is_file() and expected is None and candidate == path:
            raise ValueError(f"{candidate}: its model card lists no SHA-256 for it; refusing to load it unchecked")
