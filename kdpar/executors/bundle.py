"""Scene files shipped to remote workers, so that a worker never needs the client's folder.

:func:`make_bundle` reads the scene file and every file the oracle says it references
(``registry.get("oracle", type).referenced_files(config)``) as bytes, with their paths
relative to the deepest folder that holds them all, and the config as JSON data.
:func:`materialise` writes them under a temporary folder of the worker (once per process
and bundle digest), preserving that layout, and rebuilds the config with ``scene`` pointing
there, so relative references inside the scene resolve to the shipped copies. The bytes
are the ones the config hash covers, so the image cannot change.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from typing import Any

from kdpar import registry
from kdpar.config import Config

_materialised: dict[str, Path] = {}


def make_bundle(config: Config) -> dict[str, Any]:
    """The config as JSON data plus, when it has a scene, the scene's files as bytes."""
    raw = config.model_dump(mode="json")
    if config.scene is None:
        return {"raw": raw, "files": {}, "scene": None, "digest": None}
    scene = Path(config.scene).resolve()
    paths = [scene]
    plugin = registry.get("oracle", config.oracle.type)
    if plugin.referenced_files is not None:
        paths += [Path(p).resolve() for p in plugin.referenced_files(config)]
    root = Path(os.path.commonpath([str(p.parent) for p in paths]))
    files = {p.relative_to(root).as_posix(): p.read_bytes() for p in dict.fromkeys(paths)}
    h = hashlib.sha256()
    for rel in sorted(files):
        h.update(rel.encode() + b"\0" + hashlib.sha256(files[rel]).digest())
    return {"raw": raw, "files": files, "scene": scene.relative_to(root).as_posix(),
            "digest": h.hexdigest()}


def materialise(bundle: dict[str, Any]) -> Config:
    """The bundle's config in this process, its scene files written to a temporary folder."""
    from kdpar.config.load import validate_config

    raw = dict(bundle["raw"])
    if bundle["scene"] is not None:
        folder = _materialised.get(bundle["digest"])
        if folder is None:
            folder = Path(tempfile.mkdtemp(prefix=f"kdpar-scene-{bundle['digest'][:12]}-"))
            for rel, data in bundle["files"].items():
                target = folder / rel
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(data)
            _materialised[bundle["digest"]] = folder
        raw["scene"] = str(folder / bundle["scene"])
    return validate_config(raw)
