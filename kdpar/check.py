"""``kdpar check``: config-driven regression tests.

A render config may carry a ``regression`` block; ``kdpar check CONFIG...`` renders the
config with the block's overrides applied (validated exactly like ``--set``), compares the
image with the stored reference and reports one line per config. The pytest collector
(:mod:`kdpar.pytest_plugin`) runs the same check as a test item.

=================  ========  ==============================================================
key                default   meaning
=================  ========  ==============================================================
``reference``      required  reference file, relative to the config (``.exr``; ``.sha256``
                             only with ``exact``)
``overrides``      {}        dotted ``KEY: VALUE`` pairs applied like ``--set``: the reduced
                             render that is checked
``metric``         relmse    ``relmse`` | ``mse`` | ``psnr`` | ``flip`` (:mod:`kdpar.metrics`)
``max`` / ``min``  none      the bound: ``max`` for relmse, mse and flip; ``min`` for psnr
``exact``          false     the render must equal the stored float32 buffer bit for bit
``reference_spp``  1024      spp of a statistical reference (made by ``--update``)
=================  ========  ==============================================================

References, made only by ``kdpar check CONFIG --update`` (never silently):

* closed-form oracles (:class:`kdpar.oracle.ExactOracle`): the exact image, float32 EXR;
* any other oracle: ``reference_spp`` Sobol samples per pixel drawn from the reference
  stream (independent of every render's, see :mod:`kdpar.seeding`), half-float EXR
  (float32 if a value would overflow half);
* ``exact: true``: the reduced render itself, as a float32 EXR or, for a ``.sha256``
  reference, the sha256 of its C-ordered float32 ``(H, W, 3)`` buffer. A render is a pure
  function of config and seed, so this holds on one machine; across CPUs the last bits of
  transcendentals may differ (use a statistical bound there).

Every reference records a *scene key* (the config hash of the reduced config with sampler,
spp and seed fixed): when a check fails against a reference made for another scene, size
or oracle, the message says so.
"""

from __future__ import annotations

import glob
import hashlib
import math
import re
import tempfile
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kdpar.config import Config, RegressionConfig, config_hash, load_config
from kdpar.errors import UserError

CHECK_FAILED = 3  # exit status of ``kdpar check`` when a check fails (2: a user error)
REFERENCE_SAMPLER = "sobol"
SUFFIXES = (".exr", ".sha256")
HALF_MAX = 65000.0  # below float16's largest finite value, 65504


@dataclass(frozen=True)
class CheckTarget:
    """A config to check: the file, its regression block and the reduced config."""

    path: Path
    regression: RegressionConfig
    config: Config

    @property
    def command(self) -> str:
        return f"kdpar check {self.path} --update"


@dataclass
class CheckResult:
    """The outcome of one check (``value`` is ``None`` when nothing could be compared)."""

    config: Path
    metric: str
    value: float | None
    bound: float | None
    op: str
    passed: bool
    seconds: float
    message: str = ""
    reference: Path | None = None
    rendered: Path | None = None
    updated: str | None = None
    error: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    def line(self) -> str:
        """One line: status, config, metric, value, bound, time."""
        status = "PASS" if self.passed else ("ERROR" if self.error else "FAIL")
        head = f"{status:5s} {self.config}"
        if self.op == "==" and self.value is not None:
            head += f"  exact: {'bit-identical' if self.passed else 'differs'}"
        elif self.value is not None and self.bound is not None:
            label = "max" if self.op == "<=" else "min"
            head += (f"  {self.metric} {_fmt(self.value)} {self._relation()} {label} "
                     f"{_fmt(self.bound)}")
        elif self.value is not None:
            head += f"  {self.metric} {_fmt(self.value)}"
        head += f"  ({self.seconds:.2f} s)"
        return head + (f"  {self.message}" if self.message else "")

    def _relation(self) -> str:
        if self.passed:
            return self.op
        return {"<=": ">", ">=": "<", "==": "!="}[self.op]

    def details(self) -> str:
        """Several lines for a test report: the line, then where the images are."""
        lines = [self.line()]
        if self.rendered is not None:
            lines.append(f"  rendered:  {self.rendered}")
        if self.reference is not None:
            lines.append(f"  reference: {self.reference}")
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        value = self.value if self.value is None or math.isfinite(self.value) else None
        return {"config": str(self.config), "metric": self.metric, "value": value,
                "bound": self.bound, "op": self.op, "passed": self.passed,
                "error": self.error, "seconds": self.seconds, "message": self.message,
                "reference": str(self.reference) if self.reference else None,
                "rendered": str(self.rendered) if self.rendered else None,
                "updated": self.updated, **self.extra}


def _fmt(v: float) -> str:
    return f"{v:.4g}"


# -- loading ----------------------------------------------------------------------------

def load_target(path: str | Path) -> CheckTarget:
    """Load ``path``, check its ``regression`` block and apply its overrides."""
    path = Path(path)
    base = load_config(path)
    reg = base.regression
    if reg is None:
        raise UserError("no regression block: add one to check this config "
                        "(see docs/regression.md)", path, "regression")
    for key in reg.overrides:
        if key == "regression" or key.startswith("regression."):
            raise UserError(f"'{key}': overrides cannot change the regression block",
                            path, "regression.overrides")
    if reg.reference.suffix not in SUFFIXES:
        raise UserError(f"reference must end in {' or '.join(SUFFIXES)} "
                        f"(got '{reg.reference.name}')", path, "regression.reference")
    if reg.reference.suffix == ".sha256" and not reg.exact:
        raise UserError("a .sha256 reference needs 'exact: true'", path, "regression.reference")
    try:
        config = load_config(path, list(reg.overrides.items()))
    except UserError as exc:
        what = f"{exc.field}: {exc.message}" if exc.field else exc.message
        raise UserError(what, path, "regression.overrides") from None
    return CheckTarget(path, reg, config)


def has_regression_block(path: Path) -> bool:
    """Whether ``path`` is a YAML mapping with a ``regression`` key (unreadable: yes, so
    that loading it reports the error)."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return True
    return isinstance(data, dict) and "regression" in data


def expand_paths(args: Iterable[str | Path]) -> list[Path]:
    """Config files named by ``args``: a file as is; a folder: every ``*.yaml``/``*.yml``
    below it with a ``regression`` block; a quoted glob (``'configs/**/*.yaml'``): its
    matches, recursively."""
    out: list[Path] = []
    for arg in args:
        p = Path(arg)
        if p.is_dir():
            found = sorted(f for f in p.rglob("*") if f.suffix in (".yaml", ".yml")
                           and f.is_file() and has_regression_block(f))
            if not found:
                raise UserError("no config with a regression block in this folder", p)
            out.extend(found)
        elif not p.exists() and glob.has_magic(str(arg)):
            found = sorted(Path(f) for f in glob.glob(str(arg), recursive=True)
                           if Path(f).is_file())
            if not found:
                raise UserError("no file matches this pattern", str(arg))
            out.extend(found)
        else:
            out.append(p)
    return out


def load_targets(paths: Iterable[str | Path]) -> list[CheckTarget]:
    """Load every config first, so a user error stops the run before anything renders."""
    seen: set[Path] = set()
    targets = []
    for p in expand_paths(paths):
        key = Path(p).resolve()
        if key not in seen:
            seen.add(key)
            targets.append(load_target(p))
    return targets


def scene_key(config: Config) -> str:
    """The config hash with sampler, spp and seed fixed: what the reference depends on."""
    from kdpar import registry

    sampler = registry.get("sampler", REFERENCE_SAMPLER).params(type=REFERENCE_SAMPLER)
    samples = config.samples.model_copy(update={"spp": 1})
    return config_hash(config.replace(sampler=sampler, samples=samples, seed=0))


# -- references -------------------------------------------------------------------------

def buffer_sha256(image: np.ndarray) -> str:
    """sha256 of the C-ordered float32 ``(H, W, 3)`` buffer of ``image``."""
    return hashlib.sha256(np.ascontiguousarray(image, dtype=np.float32).tobytes()).hexdigest()


def _sha_text(image: np.ndarray, meta: dict[str, str]) -> str:
    h, w = image.shape[:2]
    lines = [f"sha256 {buffer_sha256(image)} float32 {h}x{w}x3"]
    lines += [f"{k} {v}" for k, v in meta.items()]
    return "\n".join(lines) + "\n"


_SHA_LINE = re.compile(r"^sha256 ([0-9a-f]{64}) float32 (\d+)x(\d+)x3$")


def read_sha_reference(path: Path) -> tuple[str, tuple[int, int], dict[str, str]]:
    """The digest, ``(H, W)`` and metadata of a ``.sha256`` reference."""
    lines = path.read_text(encoding="utf-8").splitlines()
    m = _SHA_LINE.match(lines[0]) if lines else None
    if m is None:
        raise UserError("not a kdpar sha256 reference (first line 'sha256 HEX float32 HxWx3')",
                        path)
    meta = dict(line.split(" ", 1) for line in lines[1:] if " " in line)
    return m.group(1), (int(m.group(2)), int(m.group(3))), meta


def read_reference(path: Path) -> tuple[np.ndarray, dict[str, str]]:
    """The reference image as stored (float16/float32) and its string metadata."""
    from kdpar.io.exr import read_exr

    try:
        rgb, _, header = read_exr(path)
    except Exception as exc:  # the OpenEXR bindings raise plain exceptions
        raise UserError(f"cannot read reference: {exc}", path) from None
    meta = {str(k): str(v) for k, v in header.items() if str(k).startswith("kdpar:")}
    return rgb, meta


def update_reference(target: CheckTarget) -> str:
    """(Re)create ``target``'s reference; returns how it was made."""
    from kdpar.io.atomic import write_text
    from kdpar.io.exr import write_exr
    from kdpar.reference import exact_image_of, reference_config
    from kdpar.render import render

    cfg, reg = target.config, target.regression
    out = reg.reference
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"kdpar:scene_key": scene_key(cfg), "kdpar:config_hash": config_hash(cfg)}
    if reg.exact:
        how = f"exact render ({cfg.sampler.type}, {cfg.samples.spp} spp, seed {cfg.seed})"
        image = render(cfg).image
        if out.suffix == ".sha256":
            write_text(out, _sha_text(image, {**meta, "kdpar:reference": how}))
        else:
            write_exr(out, image, metadata={**meta, "kdpar:reference": how})
        return how
    exact = exact_image_of(cfg)
    if exact is not None:
        how = "closed form (exact image)"
        write_exr(out, exact, metadata={**meta, "kdpar:reference": how})
        return how
    how = f"{REFERENCE_SAMPLER} {reg.reference_spp} spp (reference stream)"
    ref_cfg = reference_config(cfg, reg.reference_spp, REFERENCE_SAMPLER)
    image = render(ref_cfg).image
    half = bool(np.all(np.abs(image) < HALF_MAX))  # else float32: half would overflow
    write_exr(out, image, metadata={**meta, "kdpar:reference": how}, half=half)
    return how


# -- checking ---------------------------------------------------------------------------

def check_folder(root: Path, target: CheckTarget) -> Path:
    """Where the rendered image of ``target`` goes under ``root`` (stable per config)."""
    digest = hashlib.sha1(str(target.path.resolve()).encode()).hexdigest()[:8]
    return root / f"{target.path.stem}-{digest}"


def run_check(target: CheckTarget, out: Path) -> CheckResult:
    """Render ``target``'s reduced config into ``out`` and compare it with the reference."""
    from kdpar.io.images import write_png
    from kdpar.metrics import all_metrics
    from kdpar.render import render, write_outputs

    reg = target.regression
    t0 = time.perf_counter()
    if reg.exact:
        op, bound = "==", 0.0
    elif reg.max is not None:
        op, bound = "<=", reg.max
    else:
        op, bound = ">=", reg.min
    metric = "exact" if reg.exact else reg.metric
    result = CheckResult(config=target.path, metric=metric, value=None, bound=bound, op=op,
                         passed=False, seconds=0.0, reference=reg.reference)
    if not reg.reference.is_file():
        result.message = (f"reference {reg.reference} is missing; create it with: "
                          f"{target.command}")
        result.seconds = time.perf_counter() - t0
        return result
    try:
        if reg.reference.suffix == ".sha256":
            digest, shape, ref_meta = read_sha_reference(reg.reference)
            ref = None
        else:
            ref, ref_meta = read_reference(reg.reference)
            shape = ref.shape[:2]
        rendered = render(target.config)
    except UserError as exc:
        result.error = True
        result.message = str(exc)
        result.seconds = time.perf_counter() - t0
        return result
    image = rendered.image
    paths = write_outputs(rendered, out)
    result.rendered = paths["exr"]
    if ref is not None:
        write_png(out / "reference.png", np.asarray(ref, np.float64))
    stale = ref_meta.get("kdpar:scene_key") not in (None, scene_key(target.config))
    if image.shape[:2] != tuple(shape):
        result.message = (f"the reference is {shape[1]}x{shape[0]}, the check renders "
                          f"{image.shape[1]}x{image.shape[0]}; if the overrides changed on "
                          f"purpose, run: {target.command}")
    elif reg.exact:
        _compare_exact(result, image, ref, digest if ref is None else None)
    else:
        m = all_metrics(image, np.asarray(ref, np.float64))
        value = m[reg.metric]
        result.value = value
        result.extra["metrics"] = {k: (v if math.isfinite(v) else None) for k, v in m.items()}
        result.passed = (value <= bound) if op == "<=" else (value >= bound)
        if math.isnan(value):
            result.passed = False
    if not result.passed and stale:
        result.message += ("; the reference was made for another scene, oracle or size: "
                           f"if that change is deliberate, run: {target.command}")
    result.seconds = time.perf_counter() - t0
    return result


def _compare_exact(result: CheckResult, image: np.ndarray, ref: np.ndarray | None,
                   digest: str | None) -> None:
    img32 = np.ascontiguousarray(image, dtype=np.float32)
    if ref is None:
        got = buffer_sha256(img32)
        result.passed = got == digest
        result.value = 0.0 if result.passed else 1.0
        if not result.passed:
            result.message = f"sha256 {got[:16]}... differs from the stored {digest[:16]}..."
        return
    if ref.dtype != np.float32:
        result.message = (f"an exact reference must be float32, this one is {ref.dtype}; "
                          "re-create it with --update")
        return
    differ = int(np.count_nonzero(img32 != ref))
    result.value = float(differ)
    result.passed = differ == 0
    if not result.passed:
        worst = float(np.max(np.abs(img32.astype(np.float64) - ref)))
        result.message = f"{differ} of {img32.size} values differ (max |diff| {worst:.3g})"


def default_root() -> Path:
    """The default folder of rendered check images: ``<tmp>/kdpar-check``."""
    return Path(tempfile.gettempdir()) / "kdpar-check"


def check_configs(paths: Sequence[str | Path], update: bool = False,
                  root: Path | None = None) -> list[CheckResult]:
    """Check (after ``update``: first re-create the reference of) every config in ``paths``."""
    root = root if root is not None else default_root()
    results = []
    for target in load_targets(paths):
        how = None
        if update:
            t0 = time.perf_counter()
            how = update_reference(target)
            how += f", {time.perf_counter() - t0:.2f} s"
        res = run_check(target, check_folder(root, target))
        res.updated = how
        results.append(res)
    return results


def exit_status(results: Sequence[CheckResult]) -> int:
    """0 when every check passed, 2 when one hit a user error, else :data:`CHECK_FAILED`."""
    if any(r.error for r in results):
        return 2
    return 0 if all(r.passed for r in results) else CHECK_FAILED
