"""Campaign job files: TOML -> validated frozen dataclasses.

A job file has four tables (every key optional except where noted; defaults below)::

    [run]      directory (required), backend, checkpoint_interval, progress_interval,
               batch_size, dispatcher_share, prefix_depth
    [lattice]  the fields of rvlp_hpc.lattice.LatticeModel (n, resolution, tau, width, floor_rows)
    [design]   seed, strata, starts_per_stratum (one integer, or one per stratum), extensions
               (each a list of starts per stratum, or a table {starts = [...], mu = [...]})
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
# Keys that say how many starts each stratum gets: an extension may change them (see compare), the
# campaign id ignores them (every start is fixed by seed, stratum and draw, whatever the allocation).
ALLOCATION_KEYS = ("design.starts_per_stratum", "design.extensions")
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
    """Stratified sampling in S = Σ j: `strata` equal-width bins of S over [S_min, S_max] (the
    empty ones dropped; "stratum k" is the k-th of the rest, as in /design).

    `starts_per_stratum` is one integer for every stratum or a list with one entry per stratum
    (an unequal allocation); each entry of `extensions` is a later session's list of additional
    starts per stratum, sedimented at every μ of the job, or a table ``{starts = [...], mu =
    [...]}`` whose starts are sedimented only at the listed μ (`extension_mu[i]`, None for a
    list). Every count is capped by the stratum's population (no replacement)."""

    seed: int = 0
    strata: int = 8
    starts_per_stratum: int | tuple = 10
    extensions: tuple = ()
    # per entry of `extensions`: the μ its starts are sedimented at (sorted), None = every μ of the job
    extension_mu: tuple = field(init=False, default=())

    def __post_init__(self):
        _want_int("design.seed", self.seed, minimum=0, maximum=MAX_SEED, why="stored as a 64-bit integer")
        _want_int("design.strata", self.strata, minimum=1)
        if isinstance(self.starts_per_stratum, (list, tuple)):
            object.__setattr__(self, "starts_per_stratum",
                               _int_list("design.starts_per_stratum", self.starts_per_stratum, minimum=1))
        else:
            _want_int("design.starts_per_stratum", self.starts_per_stratum, minimum=1)
        if not isinstance(self.extensions, (list, tuple)):
            raise UserError(f"design.extensions must be a list of lists (additional starts per stratum, "
                            f"one list per extension) or of tables {{starts = [...], mu = [...]}}, got "
                            f"{_type_name(self.extensions)} ({self.extensions!r})")
        entries = [_extension_entry(f"design.extensions[{i}]", e) for i, e in enumerate(self.extensions)]
        object.__setattr__(self, "extensions", tuple(starts for starts, _ in entries))
        object.__setattr__(self, "extension_mu", tuple(mu for _, mu in entries))

    @property
    def uniform(self) -> bool:
        """One integer for every stratum and never extended unequally (the strata need not be known)."""
        return isinstance(self.starts_per_stratum, int) and not self.extensions

    def allocations(self, populations) -> list[list[int]]:
        """Cumulative starts per stratum after the first session and after each extension, each
        capped by the stratum's population: the layers of `lattice.sampling.start_order`."""
        pops = [int(p) for p in populations]
        k = len(pops)
        base = self.starts_per_stratum
        if isinstance(base, tuple) and len(base) != k:
            raise UserError(f"design.starts_per_stratum lists {len(base)} entries, but the design has {k} "
                            f"strata (the non-empty ones of design.strata = {self.strata} bins of S)")
        layers = [[min(int(n), p) for n, p in zip(base if isinstance(base, tuple) else [base] * k, pops)]]
        for i, add in enumerate(self.extensions):
            if len(add) != k:
                raise UserError(f"design.extensions[{i}] lists {len(add)} entries, but the design has {k} strata")
            layers.append([min(n + a, p) for n, a, p in zip(layers[-1], add, pops)])
        return layers

    def layer_mu(self, mus) -> list[list[bool]]:
        """[layer][i]: whether the starts of layer l (the first session, then each extension) are
        sedimented at mus[i]. The first session and every plain-list extension: at every μ, also at
        one appended to dem.mu later; a table extension only at its own `mu`."""
        return [[True] * len(mus)] + [[m is None or float(x) in m for x in mus] for m in self.extension_mu]

    def entry_content(self):
        """`extensions` as the job content records it: plain lists, tables {starts, mu} for the
        entries restricted to some μ (so jobs without such entries keep their old content)."""
        return [list(a) if m is None else {"starts": list(a), "mu": list(m)}
                for a, m in zip(self.extensions, self.extension_mu)]


def _extension_entry(key, value) -> tuple[tuple, tuple | None]:
    """(additional starts per stratum, the μ they are sedimented at or None) of one extension."""
    if not isinstance(value, dict):
        return _int_list(key, value, minimum=0), None
    _check_keys(key, value, ("starts", "mu"))
    if "starts" not in value:
        raise UserError(f"{key}.starts is required (additional starts per stratum) in a table extension")
    if "mu" not in value:
        raise UserError(f"{key}.mu is required in a table extension (the friction coefficients its starts are "
                        f"sedimented at; a plain list {key} = [...] sediments them at every mu)")
    mu = value["mu"]
    if not isinstance(mu, list) or not mu:
        raise UserError(f"{key}.mu must be a non-empty list of numbers, got {_type_name(mu)} ({mu!r})")
    mus = [_want_float(f"{key}.mu[{i}]", m, nonnegative=True) for i, m in enumerate(mu)]
    if len(set(mus)) != len(mus):
        raise UserError(f"{key}.mu lists a friction coefficient twice: {mus}")
    return _int_list(f"{key}.starts", value["starts"], minimum=0), tuple(sorted(mus))


def _int_list(key, value, *, minimum):
    if not isinstance(value, (list, tuple)) or not value:
        raise UserError(f"{key} must be a non-empty list of integers (one per stratum), got "
                        f"{_type_name(value)} ({value!r})")
    return tuple(_want_int(f"{key}[{i}]", v, minimum=minimum) for i, v in enumerate(value))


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
    max_starts: int = 0      # bound on the number of starts (the allocation, capped by Omega_L)
    max_sedimentations: int = 0   # bound on the (start, mu) pairs planned (extensions may skip some mu)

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
        out["design.starts_per_stratum"] = _plain(self.design.starts_per_stratum)
        del out["design.extension_mu"]       # part of design.extensions' entries
        if self.design.extensions:    # absent when empty: the content of jobs from before extensions
            out["design.extensions"] = self.design.entry_content()
        else:
            del out["design.extensions"]
        out.update({f"dem.{k}": v for k, v in _asdict(self.contact).items() if k != "mu"})
        if self.contact.history == "project":   # absent: the content of jobs from before the key (the
            del out["dem.history"]              # arithmetic they ran), so their run directories resume
        out.update({f"dem.{k}": v for k, v in _asdict(self.settle).items()})
        out["dem.mu"] = list(self.mus)
        return out

    def campaign_id(self) -> str:
        """Hash of the scientific content that an extension (more starts, more μ) keeps fixed:
        everything but the allocation (ALLOCATION_KEYS) and dem.mu. Two jobs of one id draw the
        same starts from every stratum (the first n of a stratum are the same for every n)."""
        c = {k: v for k, v in self.content().items()
             if k not in OPERATIONAL_KEYS and k != "dem.mu" and k not in ALLOCATION_KEYS}
        return hashlib.sha256(json.dumps(c, sort_keys=True).encode()).hexdigest()[:16]


def _asdict(obj) -> dict:
    return {f.name: getattr(obj, f.name) for f in fields(obj)}


def _plain(value):
    """Tuples as lists (the content is compared with its JSON round trip, checkpoint/job.json)."""
    return [_plain(v) for v in value] if isinstance(value, (list, tuple)) else value


def allocation_change(old: dict, new: dict) -> tuple[str | None, bool]:
    """(why the change of allocation is refused, or None; whether it extends the campaign).

    Valid extensions keep every stored start id: design.extensions may gain entries at its end
    (any shape), and a single integer starts_per_stratum may grow while there are no extensions
    (the new draws of every stratum then follow all the old ones, as before unequal allocations)."""
    key_n, key_e = ALLOCATION_KEYS
    a, b = old.get(key_n), new.get(key_n)
    ea, eb = old.get(key_e) or [], new.get(key_e) or []
    if a == b and ea == eb:
        return None, False
    if eb[:len(ea)] != ea:
        i = next((i for i, (x, y) in enumerate(zip(ea, eb)) if x != y), len(eb))
        return (f"{key_e} may only gain entries at its end (entry {i} of the stored {len(ea)} "
                f"{'differs' if i < len(eb) else 'is missing'})"), False
    if a != b:
        if ea:
            return (f"{key_n} cannot change once {key_e} has entries; add the new starts as another "
                    f"{key_e} entry"), False
        if not (isinstance(a, int) and isinstance(b, int)):
            return (f"a per-stratum {key_n} cannot change in place (start ids would move); add the new "
                    f"starts as a {key_e} entry"), False
        if b < a:
            return f"{key_n} cannot decrease ({a} -> {b}): stored starts would be dropped", False
    return None, True


def compare(old: dict, new: dict) -> tuple[list[str], bool]:
    """(keys that differ and forbid a resume, whether the change extends the campaign)."""
    bad, extends = [], False
    refused, grows = allocation_change(old, new)
    if refused:
        bad += [k for k in ALLOCATION_KEYS if old.get(k) != new.get(k)]
    extends = grows and not refused
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if a == b or key in OPERATIONAL_KEYS or key in ALLOCATION_KEYS:
            continue
        if key == "dem.mu" and a is not None and b is not None and set(a) < set(b) \
                and [m for m in b if m in a] == list(a):
            extends = True
        else:
            bad.append(key)
    return sorted(bad), extends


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
    _check_keys("design", des_d, [f.name for f in fields(DesignConfig) if f.init])
    dem_keys = [f.name for f in fields(ContactModel)] + [f.name for f in fields(SettleParams)]
    _check_keys("dem", dem_d, dem_keys)

    run = _dataclass_from("run", RunConfig, run_d)
    lattice = _dataclass_from("lattice", LatticeModel, lat_d)
    allocation = {k: des_d[k] for k in ("starts_per_stratum", "extensions") if k in des_d}
    # the allocation may be lists, which DesignConfig checks itself
    scalar = _dataclass_from("design", DesignConfig, {k: v for k, v in des_d.items() if k not in allocation})
    design = DesignConfig(seed=scalar.seed, strata=scalar.strata, **allocation)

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
    for i, only in enumerate(design.extension_mu):
        stray = [m for m in only or () if m not in mus]
        if stray:
            raise UserError(f"design.extensions[{i}].mu lists mu = {', '.join(f'{m:g}' for m in stray)}, which "
                            f"dem.mu does not ({', '.join(f'{m:g}' for m in mus)})")
    settle = _dataclass_from("dem", SettleParams,
                             {k: v for k, v in dem_d.items() if k in [f.name for f in fields(SettleParams)]})
    check_time_step(contact, settle, "dem.dt")
    starts, sedimentations = _max_starts(design, lattice, mus)
    return Job(run=run, lattice=lattice, design=design, contact=contact, settle=settle, mus=mus, text=text,
               source=source, max_starts=starts, max_sedimentations=sedimentations)


def design_strata(design: DesignConfig, lattice):
    """The design's strata [(s_lo, s_hi, population)], from the exact count of the lattice (0.6 s at
    N = 20, K = 5: done up front only for allocations that need the strata)."""
    from rvlp_hpc.lattice.counting import count
    from rvlp_hpc.lattice.sampling import make_strata
    hist = count(lattice)
    return make_strata(hist.height_sum, hist.count, design.strata)


def _max_starts(design: DesignConfig, lattice, mus) -> tuple[int, int]:
    """(starts, sedimentations) at most, refusing more starts than MAX_STARTS up front. Strata are
    capped by their populations, so a census (starts_per_stratum far above every population) is
    bounded by the exact total Omega_L, counted only then (instant for the small N a census is made
    for). An unequal allocation is checked against the strata here (one entry per stratum), so the
    lattice is counted for it; its sedimentations count each layer at the μ it is sedimented at."""
    if not design.uniform:
        layers = design.allocations([p for _, _, p in design_strata(design, lattice)])
        starts = sum(layers[-1])
        if starts > MAX_STARTS:
            raise UserError(f"design.starts_per_stratum and design.extensions allocate {starts:,} starts, more "
                            f"than the maximum {MAX_STARTS:,} (10^6 starts take ~2 GB at N = 20)")
        added = [sum(now) - sum(before) for before, now in zip([[0] * len(layers[0])] + layers, layers)]
        return starts, sum(n * sum(at) for n, at in zip(added, design.layer_mu(mus)))
    starts = design.strata * design.starts_per_stratum
    if starts > MAX_STARTS:
        from rvlp_hpc.lattice.counting import count
        total = count(lattice).total
        if total > MAX_STARTS:
            raise UserError(f"design.strata x design.starts_per_stratum = {starts:,} starts (of {total:,} "
                            f"lattice configurations) exceeds the maximum {MAX_STARTS:,} (10^6 starts take "
                            f"~2 GB at N = 20; the paper's campaign has 2*10^4)")
        starts = total
    return starts, starts * len(mus)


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
        why = allocation_change(old_content, job.content())[0] or "only more starts or another mu may be added"
        raise UserError(f"run.directory {d} holds a different campaign (id {old_id}); the job file "
                        f"differs in: {', '.join(bad)} ({why})")
    return "resume"


def disk_estimate(job: Job) -> int:
    """Bytes the finished run directory needs, generously: a fixed 2 MiB (checkpoints, HDF5
    metadata, the lattice histogram) plus twice every planned result row and start."""
    n = job.lattice.n
    row = 24 * n + 100          # positions (n, 2) and angles (n,) in float64, plus the scalars
    start = 16 * n + 100        # positions and the exact rank
    return 2 * 2**20 + 2 * (job.max_sedimentations * row + job.max_starts * start)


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
