"""The checkpoint of a render: its plan and every finished task, so a render can resume.

Layout of ``OUTDIR/checkpoint/``::

    manifest.json          {"format": 1, "config_hash": ..., "kdpar_version": ...}
    plan.npz, plan.json    the plan (its tasks, evaluations, stats) and its wall time
    task_000007.npz/.json  one finished task's TaskResult

Every file is written atomically (temporary file, then rename), the ``.npz`` before its
``.json``; the ``.json`` holds the config hash and the sha256 of its ``.npz``, so it is the
commit record: a task counts as finished only when both files exist and agree. A render
killed at any instant therefore leaves only whole tasks behind.

Records are written by one background thread, in the order they were handed over: the
render goes on while a record reaches the disk (a 2 MB write on ext4 stalled 5-60 ms in
the seconds after the last render cleared its checkpoint; the prelude's records are
written in the main process, on the render's critical path). :meth:`Checkpoint.flush`
waits for them and raises the first write's error; the render flushes when it ends,
Ctrl-C and errors included, so a record handed over is on disk before kdpar reports what
the checkpoint keeps. A write that failed is raised by the next record handed over too.

The folder is kdpar's only while it holds a kdpar ``manifest.json``: :meth:`Checkpoint.start`
refuses a ``checkpoint/`` with other files (kdpar never deletes what it did not write), and
:meth:`Checkpoint.clear` removes only the files named above (and kdpar's temporaries),
then the folder if nothing else is left in it. ``--resume`` also refuses a checkpoint
written by another kdpar version, whose tasks might not match this version's.

Values are stored exactly: arrays in the ``.npz`` (their dtype kept), everything else in
JSON (Python floats round-trip exactly through ``repr``); numpy scalars, tuples and dicts
with non-string keys are tagged so they come back as the same types. A checkpoint written
by a render whose config hash differs is refused (:class:`~kdpar.errors.UserError`): the
hash covers everything that determines the image, and nothing else, so the executor and
the worker count may change between an interrupted run and its resume.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import re
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from kdpar import __version__
from kdpar.errors import UserError
from kdpar.io.atomic import atomic_path, write_text
from kdpar.log import logger
from kdpar.samplers.base import Plan, Task, TaskResult

FORMAT = 1
# what kdpar writes into a checkpoint: the manifest, the plan, the tasks, and the
# temporaries of its atomic writes (".NAME.XXXXXXXX.SUFFIX")
OWN_FILES = re.compile(r"^(manifest\.json|plan\.(npz|json)|task_\d+\.(npz|json)|"
                       r"\.(manifest\.json|plan\.(npz|json)|task_\d+\.(npz|json))\..+)$")


def encode(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    """``value`` as JSON data; its arrays (and numpy scalars) go into ``arrays``."""
    if isinstance(value, np.ndarray | np.generic):
        if np.asarray(value).dtype.hasobject:
            raise TypeError("object arrays cannot be checkpointed")
        key = f"a{len(arrays)}"
        arrays[key] = np.asarray(value)
        return {"__array__": key, "scalar": isinstance(value, np.generic)}
    if isinstance(value, bool | int | float | str) or value is None:
        return value
    if isinstance(value, tuple):
        return {"__tuple__": [encode(v, arrays) for v in value]}
    if isinstance(value, list):
        return [encode(v, arrays) for v in value]
    if isinstance(value, dict):
        if all(isinstance(k, str) and not k.startswith("__") for k in value):
            return {k: encode(v, arrays) for k, v in value.items()}
        return {"__items__": [[encode(k, arrays), encode(v, arrays)] for k, v in value.items()]}
    raise TypeError(f"cannot checkpoint a value of type {type(value).__name__}")


def decode(data: Any, arrays: Any) -> Any:
    """The inverse of :func:`encode`."""
    if isinstance(data, list):
        return [decode(v, arrays) for v in data]
    if not isinstance(data, dict):
        return data
    if "__array__" in data:
        arr = arrays[data["__array__"]]
        return arr[()] if data["scalar"] else arr
    if "__tuple__" in data:
        return tuple(decode(v, arrays) for v in data["__tuple__"])
    if "__items__" in data:
        return {_hashable(decode(k, arrays)): decode(v, arrays) for k, v in data["__items__"]}
    return {k: decode(v, arrays) for k, v in data.items()}


def _hashable(key: Any) -> Any:
    return key.item() if isinstance(key, np.generic) else key


def _result_fields(r: TaskResult) -> dict[str, Any]:
    return {"id": r.id, "window": tuple(r.window), "channels": r.channels, "samples": r.samples,
            "evaluations": r.evaluations, "seconds": r.seconds, "stats": r.stats,
            "sanitized": r.sanitized, "max_channels": tuple(r.max_channels),
            "payload": r.payload, "sample_record": r.sample_record}


def _plan_fields(p: Plan) -> dict[str, Any]:
    def tasks(ts: list[Task]) -> list[dict[str, Any]]:
        return [{"id": t.id, "samples": t.samples, "data": t.data,
                 "done_before": t.done_before} for t in ts]

    return {"tasks": tasks(p.tasks), "evaluations": p.evaluations, "stats": p.stats,
            "sanitized": p.sanitized, "prelude": tasks(p.prelude)}


class Checkpoint:
    """The checkpoint folder of one render (``config_hash`` identifies the render)."""

    def __init__(self, folder: Path, config_hash: str):
        self.folder = Path(folder)
        self.config_hash = config_hash
        self._writer: ThreadPoolExecutor | None = None   # started by the first record
        self._pending: list[Future[None]] = []

    # -- opening -------------------------------------------------------------------------
    def _manifest(self) -> dict[str, Any] | None:
        """The kdpar manifest of the folder, or None when there is none."""
        manifest = self.folder / "manifest.json"
        if not manifest.is_file():
            return None
        try:
            data = json.loads(manifest.read_text())
        except (OSError, ValueError) as exc:
            raise UserError(f"unreadable checkpoint manifest ({exc}); remove the folder or "
                            "choose another output folder", manifest) from None
        if not isinstance(data, dict) or "format" not in data or "config_hash" not in data:
            return None
        return data

    def check_owned(self) -> None:
        """Refuse a ``checkpoint/`` that holds files but is not a kdpar checkpoint."""
        if self.folder.is_symlink() or (self.folder.exists() and not self.folder.is_dir()):
            raise UserError("is not a kdpar checkpoint folder (a file or a link); kdpar "
                            "keeps its checkpoint there: move it or choose another output "
                            "folder", self.folder)
        if self.folder.is_dir() and any(self.folder.iterdir()) and self._manifest() is None:
            raise UserError("holds files that are not a kdpar checkpoint (no kdpar "
                            "manifest.json); kdpar never deletes them and keeps its own "
                            "checkpoint there: move them or choose another output folder",
                            self.folder)

    def start(self, resume: bool) -> None:
        """Open the folder: keep and check it when resuming, else start it empty."""
        self.check_owned()
        old = self._manifest()
        if resume and old is not None:
            manifest = self.folder / "manifest.json"
            if old.get("config_hash") != self.config_hash:
                raise UserError(
                    f"the checkpoint belongs to another render (config hash "
                    f"{str(old.get('config_hash'))[:12]}, this config's is "
                    f"{self.config_hash[:12]}): only the executor may change between a run "
                    "and its resume; render without --resume to start over", manifest)
            if old.get("kdpar_version") != __version__:
                raise UserError(
                    f"the checkpoint was written by kdpar {old.get('kdpar_version')}, this is "
                    f"kdpar {__version__}: a resume must not mix the results of two versions; "
                    "render without --resume to start over", manifest)
            return
        if resume:
            logger.warning("--resume: no checkpoint in %s, rendering from the start",
                           self.folder)
        self.clear()
        self.folder.mkdir(parents=True, exist_ok=True)
        write_text(self.folder / "manifest.json", json.dumps(
            {"format": FORMAT, "config_hash": self.config_hash,
             "kdpar_version": __version__}, indent=2) + "\n")

    def clear(self) -> None:
        """Remove kdpar's files from the checkpoint (and the folder, if that empties it);
        files kdpar did not write stay where they are."""
        if not self.folder.is_dir() or self.folder.is_symlink():
            return
        if self._manifest() is None and any(self.folder.iterdir()):
            return  # not ours: check_owned refuses it before anything is written
        for p in self.folder.iterdir():
            if p.is_file() and OWN_FILES.match(p.name):
                p.unlink()
        with contextlib.suppress(OSError):
            self.folder.rmdir()

    # -- records -------------------------------------------------------------------------
    def _write(self, stem: str, fields: dict[str, Any], extra: dict[str, Any]) -> None:
        """Hand a record to the writer thread (encoded here: the bytes written are those
        of ``fields`` now, whatever happens to its arrays later)."""
        self._raise_failed()
        arrays: dict[str, np.ndarray] = {}
        meta = encode(fields, arrays)
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        if self._writer is None:
            self._writer = ThreadPoolExecutor(1, thread_name_prefix="kdpar-checkpoint")
        # the buffer itself, not a copy of it (nothing writes to ``buf`` again)
        self._pending.append(self._writer.submit(self._commit, stem, buf.getbuffer(),
                                                 {**extra, "fields": meta}))

    def _commit(self, stem: str, blob: bytes | memoryview, extra: dict[str, Any]) -> None:
        """Write a record: its ``.npz``, then the ``.json`` that commits it."""
        with atomic_path(self.folder / f"{stem}.npz", ".npz") as tmp:
            tmp.write_bytes(blob)
        record = {"config_hash": self.config_hash, "npz_sha256": hashlib.sha256(blob).hexdigest(),
                  **extra}
        write_text(self.folder / f"{stem}.json", json.dumps(record) + "\n")

    def _raise_failed(self) -> None:
        """Raise the error of the first record whose write failed, if one has; forget the
        records already written."""
        running = []
        for f in self._pending:
            if not f.done():
                running.append(f)
            elif f.exception() is not None:
                self.flush()            # every record handed over, then raises
        self._pending = running

    def flush(self) -> None:
        """Wait until every record handed over is written; raise the first failed write's
        error (the records after it are still written)."""
        pending, self._pending = self._pending, []
        errors = [e for e in (f.exception() for f in pending) if e is not None]
        if errors:
            raise errors[0]

    def close(self) -> None:
        """:meth:`flush`, then stop the writer thread."""
        try:
            self.flush()
        finally:
            if self._writer is not None:
                self._writer.shutdown()
                self._writer = None

    def _read(self, stem: str) -> tuple[dict[str, Any], dict[str, Any]] | None:
        js, npz = self.folder / f"{stem}.json", self.folder / f"{stem}.npz"
        try:
            record = json.loads(js.read_text())
            blob = npz.read_bytes()
        except (OSError, ValueError):
            return None
        if record.get("config_hash") != self.config_hash or \
                hashlib.sha256(blob).hexdigest() != record.get("npz_sha256"):
            logger.warning("ignoring inconsistent checkpoint record %s", js)
            return None
        with np.load(io.BytesIO(blob), allow_pickle=False) as arrays:
            fields = decode(record["fields"], {k: arrays[k] for k in arrays.files})
        return fields, record

    def save_plan(self, plan: Plan, seconds: float) -> None:
        self._write("plan", _plan_fields(plan), {"seconds": seconds})

    def load_plan(self) -> tuple[Plan, float] | None:
        """The saved plan and the seconds it took, or None."""
        self.flush()
        got = self._read("plan")
        if got is None:
            return None
        f, record = got
        def tasks_of(key: str) -> list[Task]:
            return [Task(id=t["id"], samples=t["samples"], data=t["data"],
                         done_before=t.get("done_before", 0)) for t in f.get(key, [])]

        tasks, prelude = tasks_of("tasks"), tasks_of("prelude")
        return Plan(tasks=tasks, evaluations=f["evaluations"], stats=f["stats"],
                    sanitized=f["sanitized"], prelude=prelude), float(record["seconds"])

    def save_result(self, result: TaskResult) -> None:
        self._write(f"task_{result.id:06d}", _result_fields(result), {"task": result.id})

    def load_results(self, task_ids: set[int]) -> dict[int, TaskResult]:
        """The finished results among ``task_ids``, by id."""
        self.flush()
        out: dict[int, TaskResult] = {}
        for js in sorted(self.folder.glob("task_*.json")):
            got = self._read(js.stem)
            if got is None:
                continue
            f, _ = got
            if f["id"] in task_ids:
                out[f["id"]] = TaskResult(**f)
        return out
