"""Campaign job files: TOML -> validated frozen dataclasses.

A job file has four tables (every key optional except where noted; defaults below)::

    [run]      directory (required), backend, checkpoint_interval, progress_interval,
               batch_size, dispatcher_share, prefix_depth
    [lattice]  the fields of rvlp_hpc.lattice.LatticeModel (n, resolution, tau, width, floor_rows)
    [design]   seed, strata, starts_per_stratum
    [dem]      mu (list, required) + the fields of rvlp_hpc.dem.ContactModel except mu
               + the fields of rvlp_hpc.dem.SettleParams

The whole file is validated here, on every rank, before MPI is initialised and before anything is
written: every problem is a UserError whose one-line message names the key (``dem.dt``, ...).
"""
from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

from rvlp_hpc.campaign.runlock import LOCK_NAME
from rvlp_hpc.cliargs import MAX_SEED, check_free_space, unwritable_reason
from rvlp_hpc.errors import UserError
from rvlp_hpc.lattice.sampling import MAX_STARTS

BACKENDS = ("auto", "shards", "mpio")
# Limit refused up front (docs/campaign.md, "Limits"): deeper prefixes multiply the stage-1 units
# without making the count faster. (The number of starts is bounded by lattice.sampling.MAX_STARTS.)
MAX_PREFIX_DEPTH = 8
# Keys that may change between sessions of one campaign without changing its results.
OPERATIONAL_KEYS = ("run.checkpoint_interval", "run.progress_interval", "run.batch_size", "run.backend",
                    "run.dispatcher_share")
# (run.backend may be restated, e.g. "auto" -> "shards", but the stored backend must be kept.)


def _type_name(value) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a table"}.get(type(value), type(value).__name__)


def _want_int(key, value, *, minimum=None, maximum=None, why=""):
    if isinstance(value, bool) or not isinstance(value, int):
        raise UserError(f"{key} must be an integer, got {_type_name(value)} ({value!r})")
    if minimum is not None and value < minimum:
        raise UserError(f"{key} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise UserError(f"{key} must be <= {maximum:,} ({why}), got {value:,}")
    return value


def _want_float(key, value, *, positive=False, nonnegative=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{key} must be a number, got {_type_name(value)} ({value!r})")
    value = float(value)
    if not math.isfinite(value):
        raise UserError(f"{key} must be finite, got {value!r}")
    if positive and not value > 0:
        raise UserError(f"{key} must be > 0, got {value!r}")
    if nonnegative and not value >= 0:
        raise UserError(f"{key} must be >= 0, got {value!r}")
    return value


def _check_keys(table: str, data: dict, allowed) -> None:
    for key in data:
        if key not in allowed:
            raise UserError(f"unknown key {table}.{key} (allowed: {', '.join(sorted(allowed))})")


def _dataclass_from(table: str, cls, data: dict, *, exclude=()):
    """Build a project dataclass from a TOML table, prefixing its error messages with the table."""
    names = [f.name for f in fields(cls) if f.name not in exclude]
    kwargs = {k: data[k] for k in names if k in data}
    for name, value in kwargs.items():   # type checks the dataclasses may not do themselves
        default = next(f.default for f in fields(cls) if f.name == name)
        if isinstance(default, str) and not isinstance(value, str):
            raise UserError(f"{table}.{name} must be a string, got {_type_name(value)} ({value!r})")
        if isinstance(default, (int, float)) and not isinstance(default, bool):
            kind = "an integer" if isinstance(default, int) else "a number"
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise UserError(f"{table}.{name} must be {kind}, got {_type_name(value)} ({value!r})")
            if isinstance(default, int) and isinstance(value, float):
                raise UserError(f"{table}.{name} must be an integer, got {value!r}")
    try:
        return cls(**kwargs)
    except UserError as exc:
        msg = str(exc)
        if msg.startswith(f"{table}: "):
            msg = msg[len(table) + 2:]
        if msg.startswith(f"{table}."):       # the key is named already (RunConfig, DesignConfig)
            raise UserError(msg) from None
        raise UserError(f"{table}.{msg}" if msg.split(" ")[0] in names else f"{table}: {msg}") from None


@dataclass(frozen=True)
class RunConfig:
    directory: str                       # run directory (relative to the current directory)
    backend: str = "auto"                # "auto" (mpio if h5py has MPI, else shards) | "shards" | "mpio"
    checkpoint_interval: float = 30.0    # s between checkpoints (lattice sums, master store.h5)
    progress_interval: float = 10.0      # s between progress lines on rank 0
    batch_size: int = 4                  # starts per sedimentation work unit (the smallest, if adaptive)
    dispatcher_share: float = 0.02       # share of a core rank 0's dispatcher may use: units grow to
                                         # keep it there (campaign/unitsize.py); 0 = fixed batch_size
    prefix_depth: int = 3                # lattice rows fixed per stage-1 work unit (subtree prefix)

    def __post_init__(self):
        if not isinstance(self.directory, str) or not self.directory.strip():
            raise UserError("run.directory must be a non-empty string")
        if self.backend not in BACKENDS:
            raise UserError(f"run.backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        object.__setattr__(self, "checkpoint_interval",
                           _want_float("run.checkpoint_interval", self.checkpoint_interval, positive=True))
        object.__setattr__(self, "progress_interval",
                           _want_float("run.progress_interval", self.progress_interval, positive=True))
        _want_int("run.batch_size", self.batch_size, minimum=1)
        share = _want_float("run.dispatcher_share", self.dispatcher_share, nonnegative=True)
        if share >= 0.5:
            raise UserError(f"run.dispatcher_share must be < 0.5 (a share of one core; 0 = fixed units), "
                            f"got {share!r}")
        object.__setattr__(self, "dispatcher_share", share)
        _want_int("run.prefix_depth", self.prefix_depth, minimum=0, maximum=MAX_PREFIX_DEPTH,
                  why="N = 20: 1,860 units at depth 3, 28,220 at depth 8; deeper only adds scheduling")


@dataclass(frozen=True)
class DesignConfig:
    """Stratified sampling in S = Σ j: `strata` equal-width bins of S over [S_min, S_max]."""

    seed: int = 0
    strata: int = 8
    starts_per_stratum: int = 10        # capped by the stratum's population (no replacement)

    def __post_init__(self):
        _want_int("design.seed", self.seed, minimum=0, maximum=MAX_SEED, why="stored as a 64-bit integer")
        _want_int("design.strata", self.strata, minimum=1)
        _want_int("design.starts_per_stratum", self.starts_per_stratum, minimum=1)


@dataclass(frozen=True)
class Job:
    """A validated campaign job. `text` is the file as submitted (stored verbatim)."""

    run: RunConfig
    lattice: object          # rvlp_hpc.lattice.LatticeModel
    design: DesignConfig
    contact: object          # rvlp_hpc.dem.ContactModel for mus[0] (the others differ only in mu)
    settle: object           # rvlp_hpc.dem.SettleParams
    mus: tuple[float, ...]
    text: str = field(repr=False, default="")
    source: str = ""
    max_starts: int = 0      # bound on the number of starts (strata x starts_per_stratum, capped by Omega_L)

    @property
    def run_dir(self) -> Path:
        return Path(self.run.directory)

    def contact_for(self, mu: float):
        from dataclasses import replace
        return replace(self.contact, mu=float(mu))

    # -- identity and comparison -------------------------------------------------------------------
    def content(self) -> dict:
        """Flat {key: value} of everything that determines results (plus the operational keys)."""
        out = {f"run.{f.name}": getattr(self.run, f.name) for f in fields(self.run)
               if f.name != "directory"}
        out.update({f"lattice.{k}": v for k, v in _asdict(self.lattice).items()})
        out.update({f"design.{f.name}": getattr(self.design, f.name) for f in fields(self.design)})
        out.update({f"dem.{k}": v for k, v in _asdict(self.contact).items() if k != "mu"})
        out.update({f"dem.{k}": v for k, v in _asdict(self.settle).items()})
        out["dem.mu"] = list(self.mus)
        return out

    def campaign_id(self) -> str:
        """Hash of the scientific content that an extension (more starts, more μ) keeps fixed."""
        c = {k: v for k, v in self.content().items()
             if k not in OPERATIONAL_KEYS and k not in ("dem.mu", "design.starts_per_stratum")}
        return hashlib.sha256(json.dumps(c, sort_keys=True).encode()).hexdigest()[:16]


def _asdict(obj) -> dict:
    return {f.name: getattr(obj, f.name) for f in fields(obj)}


def compare(old: dict, new: dict) -> tuple[list[str], bool]:
    """(keys that differ and forbid a resume, whether the change extends the campaign)."""
    bad, extends = [], False
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if a == b or key in OPERATIONAL_KEYS:
            continue
        if key == "design.starts_per_stratum" and isinstance(a, int) and isinstance(b, int) and b > a:
            extends = True
        elif key == "dem.mu" and a is not None and b is not None and set(a) < set(b) \
                and [m for m in b if m in a] == list(a):
            extends = True
        else:
            bad.append(key)
    return bad, extends


def parse_job(text: str, source: str = "<job>") -> Job:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{source}: not valid TOML: {exc}") from None
    _check_keys("job", data, ("run", "lattice", "design", "dem"))
    for table in ("run", "lattice", "design", "dem"):
        if table in data and not isinstance(data[table], dict):
            raise UserError(f"{table} must be a table ([{table}]), got {_type_name(data[table])}")
    if "run" not in data or "directory" not in data["run"]:
        raise UserError("run.directory is required (the campaign's run directory)")
    if "dem" not in data or "mu" not in data["dem"]:
        raise UserError("dem.mu is required (the list of friction coefficients)")

    from rvlp_hpc.dem.model import ContactModel, SettleParams, check_time_step
    from rvlp_hpc.lattice.model import LatticeModel

    run_d, lat_d, des_d, dem_d = (data.get(t, {}) for t in ("run", "lattice", "design", "dem"))
    _check_keys("run", run_d, [f.name for f in fields(RunConfig)])
    _check_keys("lattice", lat_d, [f.name for f in fields(LatticeModel)])
    _check_keys("design", des_d, [f.name for f in fields(DesignConfig)])
    dem_keys = [f.name for f in fields(ContactModel)] + [f.name for f in fields(SettleParams)]
    _check_keys("dem", dem_d, dem_keys)

    run = _dataclass_from("run", RunConfig, run_d)
    lattice = _dataclass_from("lattice", LatticeModel, lat_d)
    design = _dataclass_from("design", DesignConfig, des_d)

    mu = dem_d["mu"]
    if not isinstance(mu, list):
        raise UserError(f"dem.mu must be a list of numbers, got {_type_name(mu)} ({mu!r})")
    if not mu:
        raise UserError("dem.mu must list at least one friction coefficient, got []")
    mus = tuple(_want_float(f"dem.mu[{i}]", m, nonnegative=True) for i, m in enumerate(mu))
    if len(set(mus)) != len(mus):
        raise UserError(f"dem.mu lists a friction coefficient twice: {list(mus)}")
    contact_d = {k: v for k, v in dem_d.items() if k in [f.name for f in fields(ContactModel)]}
    contact_d["mu"] = mus[0]
    contact = _dataclass_from("dem", ContactModel, contact_d)
    for m in mus[1:]:                     # every μ must make a valid contact model
        _dataclass_from("dem", ContactModel, {**contact_d, "mu": m})
    settle = _dataclass_from("dem", SettleParams,
                             {k: v for k, v in dem_d.items() if k in [f.name for f in fields(SettleParams)]})
    check_time_step(contact, settle, "dem.dt")
    return Job(run=run, lattice=lattice, design=design, contact=contact, settle=settle,
               mus=mus, text=text, source=source, max_starts=_max_starts(design, lattice))


def _max_starts(design: DesignConfig, lattice) -> int:
    """Refuse more starts than MAX_STARTS, up front. Strata are capped by their populations, so a
    census (starts_per_stratum far above every population) is bounded by the exact total Omega_L,
    counted only then (instant for the small N a census is made for)."""
    starts = design.strata * design.starts_per_stratum
    if starts > MAX_STARTS:
        from rvlp_hpc.lattice.counting import count
        total = count(lattice).total
        if total > MAX_STARTS:
            raise UserError(f"design.strata x design.starts_per_stratum = {starts:,} starts (of {total:,} "
                            f"lattice configurations) exceeds the maximum {MAX_STARTS:,} (10^6 starts take "
                            f"~2 GB at N = 20; the paper's campaign has 2*10^4)")
        starts = total
    return starts


def load_job(path) -> Job:
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise UserError(f"job file {path} does not exist") from None
    except IsADirectoryError:
        raise UserError(f"job file {path} is a directory") from None
    except OSError as exc:
        raise UserError(f"job file {path}: cannot read it ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise UserError(f"job file {path} is not UTF-8 text") from None
    return parse_job(text, str(path))


def check_run_directory(job: Job) -> str:
    """Decide, without writing anything, whether the run directory can host this job.

    Returns "new" (absent or empty) or "resume" (holds this campaign). Raises UserError if it is
    not writable, is not a directory, or holds something else (another campaign, other files).
    """
    d = job.run_dir
    probe = d                  # the run directory, or its nearest existing ancestor
    while not probe.exists():
        if os.path.lexists(probe):   # exists() is False for a dangling symlink or a symlink loop
            raise UserError(f"run.directory {d}: {_broken_link(probe)}")
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe == d and not d.is_dir():
        raise UserError(f"run.directory {d} exists and is not a directory")
    if not probe.is_dir():
        raise UserError(f"run.directory {d}: {probe} is not a directory")
    reason = unwritable_reason(probe)
    if reason:
        raise UserError(f"run.directory {d} is not writable ({reason})")
    check_free_space(probe, disk_estimate(job), f"run.directory {d}: the campaign")
    if not d.exists() or all(e.name == LOCK_NAME for e in d.iterdir()):
        return "new"
    saved = d / "checkpoint" / "job.json"
    if not saved.is_file() and _only_setup_leftovers(d):
        return "new"           # a campaign killed while it was creating its run directory
    if not saved.is_file():
        raise UserError(f"run.directory {d} is not empty and holds no campaign (no checkpoint/job.json); "
                        "choose another directory")
    try:
        old = json.loads(saved.read_text())
        old_content, old_id = old["content"], old["campaign_id"]
    except (OSError, ValueError, KeyError, TypeError):
        raise UserError(f"run.directory {d}: checkpoint/job.json is unreadable or corrupt") from None
    bad, _ = compare(old_content, job.content())
    if bad:
        raise UserError(f"run.directory {d} holds a different campaign (id {old_id}); the job file "
                        f"differs in: {', '.join(bad)} (only more starts or another mu may be added)")
    return "resume"


def disk_estimate(job: Job) -> int:
    """Bytes the finished run directory needs, generously: a fixed 2 MiB (checkpoints, HDF5
    metadata, the lattice histogram) plus twice every planned result row and start."""
    n, starts = job.lattice.n, job.max_starts or job.design.strata * job.design.starts_per_stratum
    row = 24 * n + 100          # positions (n, 2) and angles (n,) in float64, plus the scalars
    start = 16 * n + 100        # positions and the exact rank
    return 2 * 2**20 + 2 * starts * (len(job.mus) * row + start)


def _broken_link(path: Path) -> str:
    try:
        os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return f"{path} is a symbolic link loop"
    try:
        target = os.readlink(path)
    except OSError:
        return f"{path} cannot be resolved"
    return f"{path} is a dangling symbolic link (its target {target} does not exist)"


def _only_setup_leftovers(d: Path) -> bool:
    """Whether `d` holds nothing but what `rvlp run` writes before checkpoint/job.json."""
    for entry in d.iterdir():
        if entry.name == "checkpoint" and entry.is_dir():
            if any(not p.name.endswith(".tmp") for p in entry.iterdir()):
                return False
        elif entry.name not in ("job.toml", "log.txt", LOCK_NAME):
            return False
    return True
