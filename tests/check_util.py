"""Helpers of the ``kdpar check`` tests: config copies in a temporary folder, the CLI."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from tests.cli_util import run_cli

ROOT = Path(__file__).resolve().parents[1]


def copy_config(name: str, dest: Path, *, copy_reference: bool = True,
                scene_edit: Callable[[dict], None] | None = None, **changes: Any) -> Path:
    """Copy ``configs/<name>`` (and its reference) into ``dest``; ``changes`` are dotted
    ``key=value`` edits of the raw YAML (``regression__max=0.1`` sets ``regression.max``).
    The scene stays where it is unless ``scene_edit`` edits a copy of its raw YAML."""
    src = ROOT / "configs" / name
    raw = yaml.safe_load(src.read_text())
    if raw.get("scene"):
        scene = (src.parent / raw["scene"]).resolve()
        raw["scene"] = str(scene)
        if scene_edit is not None:
            scene_raw = yaml.safe_load(scene.read_text())
            scene_edit(scene_raw)
            dest.mkdir(parents=True, exist_ok=True)
            # not scene.name: a scene and its config may share a name (three_balls.yaml)
            scene_copy = f"scene_{scene.name}"
            (dest / scene_copy).write_text(yaml.safe_dump(scene_raw, sort_keys=False))
            raw["scene"] = scene_copy
    ref_src = (src.parent / raw["regression"]["reference"]).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    ref_dst = dest / "refs" / ref_src.name
    if copy_reference:
        ref_dst.parent.mkdir(exist_ok=True)
        shutil.copy(ref_src, ref_dst)
    raw["regression"]["reference"] = f"refs/{ref_src.name}"
    raw["output"]["dir"] = "out"
    for key, value in changes.items():
        node = raw
        parts = key.split("__")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        if value is None:
            node.pop(parts[-1], None)
        else:
            node[parts[-1]] = value
    path = dest / Path(name).name
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def run_main(*args: str) -> tuple[int, str, str]:
    """``kdpar ARGS...`` through :func:`kdpar.cli.main`: (exit status, stdout, stderr)."""
    return run_cli(*args)
