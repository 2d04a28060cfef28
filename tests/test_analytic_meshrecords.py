"""The disk cache of a mesh object's records (oracles/analytic/meshrecords.py): a hit gives
the very arrays and record types a build gives, the key follows everything that decides
them, and a broken entry is rebuilt."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import trimesh

from oracles.analytic import bvh, meshrecords
from oracles.analytic.oracle import AnalyticOracle, AnalyticParams
from oracles.analytic.scene import read_scene
from tests.test_analytic_scene import BASE, mesh_object, write


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(bvh, "CACHE_MIN_TRIANGLES", 100)
    return tmp_path / "cache" / "kdpar" / "mesh_records"


def _knot_scene(tmp_path, **placement):
    s = copy.deepcopy(BASE)
    s["objects"].append({"type": "mesh", "material": "red", **placement,
                         "generator": {"type": "knot", "segments": 64, "sides": 8,
                                       "spikes": 8}})
    return s


def _flat(scene_path):
    return AnalyticOracle(scene_path, 16, 16, AnalyticParams()).flat


def test_a_cached_mesh_gives_the_built_records(tmp_path, cache, monkeypatch):
    scene = write(tmp_path, _knot_scene(tmp_path, translate=[0.1, 0.0, 0.0]))
    built = _flat(scene)
    assert sorted(p.name.split(".", 1)[1] for p in cache.iterdir()) == ["nodes.npy",
                                                                      "tris.npy"]
    loads = []
    load = meshrecords.load
    monkeypatch.setattr(meshrecords, "load", lambda key: loads.append(load(key)) or loads[-1])
    hit = _flat(scene)
    assert len(loads) == 1 and loads[0] is not None          # the entry, not a build
    for name in ("tris", "nodes", "prims"):
        a, b = getattr(built, name), getattr(hit, name)
        assert a.dtype == b.dtype and a.dtype.isalignedstruct == b.dtype.isalignedstruct
        assert a.tobytes() == b.tobytes(), name


def test_the_key_follows_the_object_and_a_broken_entry_is_rebuilt(tmp_path, cache,
                                                                 monkeypatch):
    scene = write(tmp_path, _knot_scene(tmp_path))
    built = _flat(scene)
    write(tmp_path, _knot_scene(tmp_path, translate=[0.0, 0.2, 0.0]))
    moved = _flat(scene)   # another placement: its own entry, other triangles
    assert len(list(cache.iterdir())) == 4
    assert moved.tris.tobytes() != built.tris.tobytes()
    write(tmp_path, _knot_scene(tmp_path))
    for entry in cache.glob("*.tris.npy"):
        entry.write_bytes(b"not an npy")
    again = _flat(scene)  # rebuilt from the mesh, and rewritten
    assert again.tris.tobytes() == built.tris.tobytes()
    parsed = read_scene(scene)
    obj, red = parsed.objects[-1], list(parsed.materials).index("red")
    last = len(parsed.objects) - 1
    key = meshrecords.entry_key(obj, last, red, scene)
    assert (cache / f"{key}.tris.npy").stat().st_size > 1000
    # and the key follows the material and the code
    assert meshrecords.entry_key(obj, last, red + 1, scene) != key
    monkeypatch.setattr(meshrecords, "code_version", lambda: "other code")
    assert meshrecords.entry_key(obj, last, red, scene) != key
    monkeypatch.undo()
    monkeypatch.setattr(bvh, "triangle_rows", lambda tri, mat: None)   # a replaced function
    assert meshrecords.entry_key(obj, last, red, scene) != key


def test_a_pipe_or_a_gltf_is_never_cached(tmp_path, cache):
    import os

    from oracles.analytic.scene import Mesh

    os.mkfifo(tmp_path / "pipe.ply")      # reading it would block
    (tmp_path / "m.gltf").write_text("{}")
    for name in ("pipe.ply", "m.gltf"):
        obj = Mesh(type="mesh", file=name, material="red")
        assert meshrecords.entry_key(obj, 0, 0, tmp_path / "scene.yaml") is None


def test_a_broken_node_array_is_not_loaded(tmp_path, cache):
    scene = write(tmp_path, _knot_scene(tmp_path))
    _flat(scene)
    (nodes_file,) = cache.glob("*.nodes.npy")
    key = nodes_file.name.split(".")[0]
    rows, nodes = meshrecords.load(key)
    inner = np.flatnonzero(nodes["count"] == 0)
    bad = nodes.copy()
    bad["first"][inner[-1]] = len(nodes) - 1      # a child past the end
    np.save(nodes_file, bad)
    assert meshrecords.load(key) is None
    bad = nodes.copy()
    bad["first"][inner[0]] = inner[0]             # a node its own child: a cycle
    np.save(nodes_file, bad)
    assert meshrecords.load(key) is None


def test_a_mesh_file_enters_the_key_by_its_bytes(tmp_path, cache):
    (tmp_path / "meshes").mkdir()
    mesh = tmp_path / "meshes" / "ico.ply"
    trimesh.creation.icosphere(subdivisions=3).export(mesh)   # 1280 triangles
    s = copy.deepcopy(BASE)
    s["objects"].append(mesh_object("meshes/ico.ply"))
    scene = write(tmp_path, s)
    first = _flat(scene)
    trimesh.creation.icosphere(subdivisions=3, radius=0.5).export(mesh)
    second = _flat(scene)
    assert second.tris.tobytes() != first.tris.tobytes()
    assert len(list(cache.glob("*.tris.npy"))) == 2


def test_a_small_mesh_is_not_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    _flat(write(tmp_path, _knot_scene(tmp_path)))    # 1024 triangles < 20 000
    assert not (tmp_path / "cache" / "kdpar" / "mesh_records").exists()
