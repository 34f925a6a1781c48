"""Shipped files checked against their model cards' SHA-256 digests before they are loaded."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sb3_multisoc import controllers
from sb3_multisoc.run.integrity import card_digests, check_shipped, verify_folder

SB3_MULTISOC = str(Path(sys.executable).parent / "sb3-multisoc")


def test_every_shipped_folder_matches_its_card() -> None:
    for name, path in controllers.shipped_models().items():
        assert card_digests(path.parent), name
        assert verify_folder(path.parent) == [], name
        check_shipped(path)


@pytest.fixture()
def tampered(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the shipped models where one byte of multisoc_r3h0's .zip is changed; the factory looks there."""
    root = tmp_path / "pretrained"
    shutil.copytree(controllers.PRETRAINED_DIR / "multisoc_r3h0", root / "multisoc_r3h0")
    model = root / "multisoc_r3h0" / "multisoc_r3h0.zip"
    data = bytearray(model.read_bytes())
    data[len(data) // 2] ^= 0xFF
    model.write_bytes(bytes(data))
    monkeypatch.setattr(controllers, "PRETRAINED_DIR", root)
    return root / "multisoc_r3h0"


def test_a_changed_file_is_refused_by_name(tampered: Path) -> None:
    with pytest.raises(ValueError, match=r"multisoc_r3h0\.zip does not match the SHA-256 in its model card"):
        controllers.make_controller_factory("multisoc_r3h0")
    problems = verify_folder(tampered)
    assert len(problems) == 1 and "multisoc_r3h0.zip" in problems[0]
    (tampered / "vecnormalize.pkl").unlink()
    assert any("missing" in p for p in verify_folder(tampered))


def test_verify_command(tmp_path: Path) -> None:
    ok = subprocess.run([SB3_MULTISOC, "verify", "multisoc_r5h20"], capture_output=True, text=True)
    assert ok.returncode == 0 and ok.stdout.strip() == "multisoc_r5h20: ok"
    folder = tmp_path / "copy"
    shutil.copytree(controllers.PRETRAINED_DIR / "multisoc_r3h0", folder)
    (folder / "metrics.json").write_text("{}")
    bad = subprocess.run([SB3_MULTISOC, "verify", str(folder)], capture_output=True, text=True)
    assert bad.returncode == 1 and "FAILED" in bad.stdout and "metrics.json" in bad.stdout
    none = subprocess.run([SB3_MULTISOC, "verify", str(tmp_path / "nothing")], capture_output=True, text=True)
    assert none.returncode == 2 and "neither a shipped model" in none.stderr
