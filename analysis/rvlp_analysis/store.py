"""Read and validate a campaign store (docs/store-format.md, format version 1).

Everything the analysis uses comes through `open_store`, which checks the layout and refuses
anything that is not a consistent rvlp store with an `AnalysisError` naming the problem. A partial
campaign (`complete = False`, or fewer rows than `planned` for a mu) is accepted and reported in
`Store.warnings`.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .errors import AnalysisError

FORMAT = "rvlp-store"
FORMAT_VERSION = 1
STATUS_SETTLED = 0


@dataclass
class Lattice:
    n: int
    resolution: int
    tau: float
    width: float
    floor_rows: int
    total: int                 # exact number of lattice-stable configurations
    height_sum: np.ndarray     # int64 [M]
    phi: np.ndarray            # float64 [M]
    count: np.ndarray          # float64 [M], Omega_L(S)
    count_exact: list          # Python ints [M]


@dataclass
class Design:
    kind: str
    seed: int
    stratum: np.ndarray
    s_lo: np.ndarray
    s_hi: np.ndarray
    n_starts: np.ndarray
    population: np.ndarray     # float64 [K]
    allocation: np.ndarray = None   # int64 [L, K]: cumulative starts per stratum after each session
    inclusion_probability: np.ndarray = None   # float64 [K]: n_starts / population (per start drawn)
    # which sessions' starts each mu sediments (stores before mu-restricted extensions: every one)
    mu: np.ndarray = None           # float64 [M]
    layer_mu: np.ndarray = None     # bool [L, M]: the starts of session l are sedimented at mu m
    allocation_mu: np.ndarray = None   # int64 [M, L, K]: cumulative starts per stratum at mu m
    inclusion_probability_mu: np.ndarray = None   # float64 [M, K]: allocation_mu[:, -1] / population

    def n_starts_at(self, mu) -> np.ndarray:
        """Starts per stratum planned at `mu` (n_starts where the store does not restrict any)."""
        if self.mu is None or float(mu) not in self.mu.tolist():
            return self.n_starts
        return self.allocation_mu[self.mu.tolist().index(float(mu)), -1]

    def planned_ids(self, mu, n_starts: int) -> np.ndarray:
        """The sorted start ids planned at `mu` (of the `n_starts` in /starts): the ids of every
        session sedimented at it (layer-major start ids, docs/store-format.md)."""
        if self.mu is None or float(mu) not in self.mu.tolist():
            return np.arange(n_starts, dtype=np.int64)
        added = np.diff(self.allocation, axis=0, prepend=0).sum(axis=1)
        bounds = np.concatenate([[0], np.cumsum(added)])
        at = self.layer_mu[:, self.mu.tolist().index(float(mu))]
        return np.concatenate([np.arange(bounds[l], bounds[l + 1], dtype=np.int64)
                               for l in np.flatnonzero(at)] or [np.zeros(0, np.int64)])


@dataclass
class Starts:
    start_id: np.ndarray       # int64 [S], 0..S-1
    stratum: np.ndarray        # int64 [S]
    height_sum: np.ndarray     # int64 [S]
    phi_lattice: np.ndarray    # float64 [S]
    positions: np.ndarray = None   # (S, N, 2) lattice centres, if stored and loaded


@dataclass
class MuResults:
    mu: float
    planned: int
    group: str
    start_id: np.ndarray       # sorted
    status: np.ndarray
    phi: np.ndarray
    phi_lattice: np.ndarray
    positions: np.ndarray      # (R, N, 2)
    extra: dict                # coordination, mu_min, ... (whatever of them is present)

    @property
    def settled(self) -> np.ndarray:
        return self.status == STATUS_SETTLED

    @property
    def n_rows(self) -> int:
        return len(self.start_id)


@dataclass
class Store:
    path: str
    complete: bool
    campaign_id: str
    job_toml: str
    attrs: dict
    lattice: Lattice
    design: Design
    starts: Starts
    results: dict              # mu (float) -> MuResults, increasing mu
    width: float
    warnings: list = field(default_factory=list)

    @property
    def mus(self) -> list:
        return sorted(self.results)


def _attr(obj, name, where, kind=None):
    if name not in obj.attrs:
        raise AnalysisError(f"{where} has no attribute '{name}'")
    v = obj.attrs[name]
    if isinstance(v, bytes):
        v = v.decode()
    if isinstance(v, np.ndarray) and v.shape == ():
        v = v[()]
    if kind is not None:
        try:
            v = kind(v)
        except (TypeError, ValueError):
            raise AnalysisError(f"{where} attribute '{name}' is not a {kind.__name__}: {v!r}") from None
    return v


def _ds(group, name, where, ndim=1, dtype_kind=None, length=None, read=None):
    """The checked contents of dataset `group[name]` (`read`: arrays already read, by dataset name)."""
    if name not in group:
        raise AnalysisError(f"store {where} has no dataset '{name}'")
    obj = group[name]
    import h5py
    if not isinstance(obj, h5py.Dataset):
        raise AnalysisError(f"store {where}/{name} is not a dataset")
    try:
        a = read[obj.name] if read and obj.name in read else obj[()]
    except Exception as exc:  # h5py raises OSError/KeyError/... on damaged data
        raise AnalysisError(f"store {where}/{name} cannot be read ({exc.__class__.__name__}: "
                            f"{str(exc).splitlines()[0] if str(exc) else 'corrupt'})") from None
    if a.ndim != ndim:
        raise AnalysisError(f"store {where}/{name} has {a.ndim} dimensions, expected {ndim}")
    if length is not None and a.shape[0] != length:
        raise AnalysisError(f"store {where}/{name} has {a.shape[0]} rows, expected {length}")
    if dtype_kind == "str":
        a = [x.decode() if isinstance(x, bytes) else str(x) for x in a]
    elif dtype_kind == "int":
        if a.dtype.kind not in "iu":
            raise AnalysisError(f"store {where}/{name} has dtype {a.dtype}, expected integers")
        a = a.astype(np.int64)
    elif dtype_kind == "float":
        if a.dtype.kind not in "iuf":
            raise AnalysisError(f"store {where}/{name} has dtype {a.dtype}, expected numbers")
        a = a.astype(np.float64)
    return a


def _group(f, name):
    import h5py
    if name not in f or not isinstance(f[name], h5py.Group):
        raise AnalysisError(f"store has no group '/{name}' (not a complete rvlp store?)")
    return f[name]


def job_mus_of(job_toml) -> list:
    """The friction coefficients the store's job lists ([] if it has no readable job)."""
    import tomllib
    try:
        mus = tomllib.loads(str(job_toml)).get("dem", {}).get("mu", [])
        return [float(m) for m in mus] if isinstance(mus, list) else []
    except (tomllib.TOMLDecodeError, TypeError, ValueError, AttributeError):
        return []


def start_strata(allocation) -> np.ndarray:
    """Stratum of every start id under the layered order of docs/store-format.md: session by
    session (rows of `allocation`, cumulative), within one draw-major (draw j of every stratum that
    has it, then draw j + 1)."""
    out, prev = [], np.zeros(np.shape(allocation)[1], np.int64)
    for row in np.asarray(allocation, np.int64):
        for j in range(int(prev.min(initial=0)), int(row.max(initial=0))):
            out.append(np.flatnonzero((prev <= j) & (j < row)))
        prev = row
    return np.concatenate(out).astype(np.int64) if out else np.zeros(0, np.int64)


def _read_allocation(g, design):
    """The optional /design allocation layers and inclusion probabilities, checked against n_starts."""
    k = len(design.n_starts)
    if "allocation" in g:
        a = _ds(g, "allocation", "/design", ndim=2, dtype_kind="int")
        if a.shape[0] == 0 or a.shape[1] != k:
            raise AnalysisError(f"store /design/allocation has shape {a.shape}, expected (L >= 1, {k})")
        if not np.array_equal(a[-1], design.n_starts) or np.any(a < 0) or np.any(np.diff(a, axis=0) < 0):
            raise AnalysisError("store /design/allocation must be non-decreasing per stratum and end at n_starts")
        design.allocation = a
    if "inclusion_probability" in g:
        p = _ds(g, "inclusion_probability", "/design", dtype_kind="float", length=k)
        if not np.allclose(p, design.n_starts / design.population, rtol=1e-12, atol=0):
            raise AnalysisError("store /design/inclusion_probability differs from n_starts / population")
        design.inclusion_probability = p
    if "mu" in g:
        _read_mu_allocation(g, design)


def _read_mu_allocation(g, design):
    """The optional per-mu record (/design/mu, layer_mu, allocation_mu, inclusion_probability_mu),
    each checked against the allocation layers it follows from."""
    if design.allocation is None:
        raise AnalysisError("store /design has mu but no allocation")
    mus = _ds(g, "mu", "/design", dtype_kind="float")
    l, k = design.allocation.shape
    at = _ds(g, "layer_mu", "/design", ndim=2, dtype_kind="int")
    if at.shape != (l, len(mus)) or not np.isin(at, (0, 1)).all() or (len(mus) and not at[0].all()):
        raise AnalysisError(f"store /design/layer_mu must be 0/1 of shape ({l}, {len(mus)}) with the first "
                            "session at every mu")
    per_mu = _ds(g, "allocation_mu", "/design", ndim=3, dtype_kind="int")
    added = np.diff(design.allocation, axis=0, prepend=0)
    want = np.cumsum(added[None, :, :] * at.T[:, :, None], axis=1)
    if per_mu.shape != want.shape or not np.array_equal(per_mu, want):
        raise AnalysisError("store /design/allocation_mu differs from the allocation layers sedimented at each "
                            "mu (/design/layer_mu)")
    p = _ds(g, "inclusion_probability_mu", "/design", ndim=2, dtype_kind="float")
    if p.shape != (len(mus), k) or not np.allclose(p, per_mu[:, -1] / design.population[None, :],
                                                   rtol=1e-12, atol=0):
        raise AnalysisError("store /design/inclusion_probability_mu differs from allocation_mu / population")
    design.mu, design.layer_mu, design.allocation_mu, design.inclusion_probability_mu = \
        mus, at.astype(bool), per_mu, p


RESULT_FIELDS = ("start_id", "status", "phi", "phi_lattice", "positions")
EXTRA_FIELDS = ("coordination", "mu_min", "max_force_residual", "sliding_fraction", "steps",
                "sim_time", "wall_time")


def _row_block(space, vshape=None):
    """(first row, rows) of a selection that is one block of whole rows (all of every other axis;
    `vshape`: the dataset's shape, for the virtual side), else None. A source selection "all" is
    (0, None): the leading rows, as many as the virtual block has."""
    from h5py import h5s
    kind = space.get_select_type()
    if kind == h5s.SEL_ALL and vshape is None:
        return 0, None
    if kind != h5s.SEL_HYPERSLABS or not space.is_regular_hyperslab():
        return None
    start, stride, count, block = space.get_regular_hyperslab()
    if any(c != 1 for c in count[1:]) or (count[0] != 1 and stride[0] != block[0]):
        return None
    if vshape is not None and (any(s_ != 0 for s_ in start[1:]) or tuple(block[1:]) != tuple(vshape[1:])):
        return None
    return int(start[0]), int(count[0] * block[0])


def _open_source(src):
    """A source file opened read-only through the low-level API (the high-level h5py.File's
    close costs milliseconds; at 1024 shards seconds), without file locking as `rvlp status`."""
    from h5py import h5f, h5p
    fapl = h5p.create(h5p.FILE_ACCESS)
    fapl.set_file_locking(False, True)
    return h5f.open(os.fsencode(src), h5f.ACC_RDONLY, fapl=fapl)


def _root_attr(fid, name):
    """A string attribute of a file's root group (None if absent or not a string)."""
    import h5py
    v = h5py.Group(h5py.h5g.open(fid, b"/")).attrs.get(name.decode())
    return v.decode() if isinstance(v, bytes) else v


def _read_rows(fid, name, dset_name, s0, rows, out):
    """Rows [s0, s0 + rows) of dataset `dset_name` of the open source `fid` into `out` (contiguous)."""
    from h5py import h5d, h5s
    try:
        d = h5d.open(fid, dset_name.encode())
    except KeyError:
        d = None
    shape = d.shape if d is not None else ()
    if d is None or len(shape) != out.ndim or shape[1:] != out.shape[1:] or shape[0] < s0 + rows:
        raise AnalysisError(f"{name} has no dataset {dset_name} with the {s0 + rows} rows the store "
                            "maps (a shard truncated or replaced?)")
    if rows:
        fspace = d.get_space()
        fspace.select_hyperslab((s0,) + (0,) * (out.ndim - 1), out.shape)
        d.read(h5s.create_simple(out.shape), fspace, out)
    d.close()


def _read_sources(f, path, campaign_id, fields):
    """The virtual datasets `fields` of every /results group, read shard by shard; returns
    {dataset name: array}. Each source file (shard) is checked — it exists and carries the store's
    campaign id — and opened once, for all its rows of all datasets.

    Reading through the virtual datasets instead makes HDF5 open every source again for every
    dataset read (52 datasets x 1024 shards at 1024 ranks: 27 CPU-s; benchmarks.md, "A store of
    1024 shards"). Without the checks a missing shard reads as HDF5's fill value (start_id 0 many
    times) and a shard copied in from another campaign reads as if it were this campaign's. A
    mapping that is not a block of whole rows (not written by the campaign) is read through HDF5."""
    import h5py
    pieces, names, out = {}, set(), {}
    for group in f["results"].values():
        if not isinstance(group, h5py.Group):
            continue
        for field_name in fields:
            ds = group.get(field_name)
            if not (isinstance(ds, h5py.Dataset) and ds.is_virtual):
                continue
            maps = ds.virtual_sources()
            names |= {m.file_name for m in maps}
            blocks = [(_row_block(m.vspace, ds.shape), _row_block(m.src_space)) for m in maps]
            if any(v is None or s_ is None or s_[1] not in (None, v[1]) or "%" in m.file_name
                   or m.file_name == "." for (v, s_), m in zip(blocks, maps)):
                continue                          # read through the virtual dataset
            arr = np.full(ds.shape, ds.fillvalue, ds.dtype)   # unmapped rows read as HDF5 reads them
            out[ds.name] = arr
            for ((v0, rows), (s0, _)), m in zip(blocks, maps):
                pieces.setdefault(m.file_name, []).append((arr, v0, rows, m.dset_name, s0))
    here = os.path.dirname(os.path.abspath(path))
    for name in sorted(names):
        src = name if os.path.isabs(name) else os.path.join(here, name)
        if not os.path.isfile(src):
            raise AnalysisError(f"store refers to {name}, which is missing (a shard deleted or moved?)")
        try:
            shard = _open_source(src)
        except OSError as exc:
            raise AnalysisError(f"{name} cannot be read (truncated or corrupt): "
                                f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
        try:
            owner = _root_attr(shard, b"campaign_id")
            if owner != campaign_id:
                raise AnalysisError(f"{name} belongs to campaign {owner}, the store to {campaign_id} "
                                    "(a shard copied in from another campaign?)")
            for arr, v0, rows, dset_name, s0 in pieces.get(name, []):
                _read_rows(shard, name, dset_name, s0, rows, arr[v0:v0 + rows])
        finally:
            shard.close()
    return out


def open_store(path, *, load_positions: bool = True) -> Store:
    """Open `path` (a store.h5 or a run directory containing one) and validate it."""
    import h5py
    path = os.fspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, "store.h5")
    if not os.path.exists(path):
        raise AnalysisError(f"{path}: no such file")
    if not h5py.is_hdf5(path):
        raise AnalysisError(f"{path} is not an HDF5 file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise AnalysisError(f"{path} cannot be opened as HDF5 (truncated or corrupt): "
                            f"{str(exc).splitlines()[0]}") from None
    try:
        with f:
            return _read(f, path, load_positions)
    except AnalysisError as exc:
        raise AnalysisError(f"{path}: {exc}") from None
    except (OSError, KeyError, RuntimeError, ValueError) as exc:
        raise AnalysisError(f"{path}: store cannot be read (truncated or corrupt): "
                            f"{exc.__class__.__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None


def _read(f, path, load_positions) -> Store:
    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != FORMAT:
        raise AnalysisError(f"not an rvlp campaign store (root attribute format = {fmt!r}, "
                            f"expected {FORMAT!r})")
    version = _attr(f, "format_version", "store root")
    if isinstance(version, (bool, np.bool_)) or not isinstance(version, (int, np.integer)):
        raise AnalysisError(f"store root attribute 'format_version' must be an integer, got {version!r}")
    if version != FORMAT_VERSION:
        raise AnalysisError(f"store format_version {version} is not supported (this reader: {FORMAT_VERSION})")
    warnings = []
    complete = bool(f.attrs.get("complete", False))
    attrs = {k: (v.decode() if isinstance(v, bytes) else (v.item() if isinstance(v, np.generic) else v))
             for k, v in f.attrs.items()}

    g = _group(f, "lattice")
    hs = _ds(g, "height_sum", "/lattice", dtype_kind="int")
    m = len(hs)
    if m == 0:
        raise AnalysisError("store /lattice is empty")
    if np.any(np.diff(hs) <= 0):
        raise AnalysisError("store /lattice/height_sum is not strictly increasing")
    count_exact = [int(c) for c in _ds(g, "count_exact", "/lattice", dtype_kind="str", length=m)] \
        if "count_exact" in g else None
    count = _ds(g, "count", "/lattice", dtype_kind="float", length=m)
    if count_exact is None:
        count_exact = [int(round(c)) for c in count]
    if np.any(count < 0):
        raise AnalysisError("store /lattice/count has negative entries")
    try:
        total = int(_attr(g, "total", "/lattice", str))
    except ValueError:
        raise AnalysisError("store /lattice attribute 'total' is not an integer") from None
    if total != sum(count_exact):
        raise AnalysisError(f"store /lattice: total {total} != sum of count_exact {sum(count_exact)}")
    lattice = Lattice(
        n=_attr(g, "n", "/lattice", int), resolution=_attr(g, "resolution", "/lattice", int),
        tau=_attr(g, "tau", "/lattice", float), width=_attr(g, "width", "/lattice", float),
        floor_rows=_attr(g, "floor_rows", "/lattice", int), total=total, height_sum=hs,
        phi=_ds(g, "phi", "/lattice", dtype_kind="float", length=m), count=count,
        count_exact=count_exact)

    g = _group(f, "design")
    k = len(_ds(g, "stratum", "/design", dtype_kind="int"))
    design = Design(
        kind=str(_attr(g, "kind", "/design", str)), seed=int(g.attrs.get("seed", -1)),
        stratum=_ds(g, "stratum", "/design", dtype_kind="int", length=k),
        s_lo=_ds(g, "s_lo", "/design", dtype_kind="int", length=k),
        s_hi=_ds(g, "s_hi", "/design", dtype_kind="int", length=k),
        n_starts=_ds(g, "n_starts", "/design", dtype_kind="int", length=k),
        population=_ds(g, "population", "/design", dtype_kind="float", length=k))
    if design.kind != "stratified-height-sum":
        raise AnalysisError(f"store /design kind {design.kind!r} is not supported")
    if k == 0:
        raise AnalysisError("store /design has no strata")
    if not np.array_equal(design.stratum, np.arange(k)):
        raise AnalysisError("store /design/stratum is not 0..K-1")
    if np.any(design.n_starts < 0) or np.any(design.n_starts > design.population):
        raise AnalysisError("store /design: n_starts must be between 0 and population")
    _read_allocation(g, design)

    g = _group(f, "starts")
    s = len(_ds(g, "start_id", "/starts", dtype_kind="int"))
    starts = Starts(
        start_id=_ds(g, "start_id", "/starts", dtype_kind="int", length=s),
        stratum=_ds(g, "stratum", "/starts", dtype_kind="int", length=s),
        height_sum=_ds(g, "height_sum", "/starts", dtype_kind="int", length=s),
        phi_lattice=_ds(g, "phi_lattice", "/starts", dtype_kind="float", length=s),
        positions=_ds(g, "positions", "/starts", ndim=3, dtype_kind="float", length=s)
        if load_positions and "positions" in g else None)
    if not np.array_equal(starts.start_id, np.arange(s)):
        raise AnalysisError("store /starts/start_id is not 0..S-1 (duplicate or missing start ids)")
    if s and (starts.stratum.min() < 0 or starts.stratum.max() >= k):
        raise AnalysisError("store /starts/stratum refers to a stratum not in /design")
    per = np.bincount(starts.stratum, minlength=k)
    if np.any(per > design.n_starts):
        raise AnalysisError("store /starts has more starts in a stratum than /design/n_starts")
    if design.allocation is not None and s == int(design.n_starts.sum()) and \
            not np.array_equal(starts.stratum, start_strata(design.allocation)):
        raise AnalysisError("store /starts/stratum is not in the order /design/allocation gives the start ids")
    lo, hi = design.s_lo[starts.stratum], design.s_hi[starts.stratum]
    if np.any((starts.height_sum < lo) | (starts.height_sum > hi)):
        raise AnalysisError("store /starts/height_sum lies outside its stratum's [s_lo, s_hi]")
    if np.any(per < design.n_starts):
        warnings.append(f"/starts holds {per.sum()} of the {design.n_starts.sum()} designed starts")

    width = float(f["dem"].attrs.get("width", lattice.width)) if "dem" in f else lattice.width

    g = _group(f, "results")
    read = _read_sources(f, path, str(attrs.get("campaign_id", "")),
                         RESULT_FIELDS[:4] + (RESULT_FIELDS[4:] if load_positions else ()) + EXTRA_FIELDS)
    results = {}
    for name in g:
        rg = g[name]
        where = f"/results/{name}"
        if not name.startswith("mu_"):
            raise AnalysisError(f"store {where}: unexpected group (expected mu_<value>)")
        mu = _attr(rg, "mu", where, float)
        planned = _attr(rg, "planned", where, int)
        planned_ids = design.planned_ids(mu, s)
        if design.mu is not None and planned != len(planned_ids):
            raise AnalysisError(f"store {where} attribute 'planned' is {planned}, but /design plans "
                                f"{len(planned_ids)} starts at mu = {mu:g}")
        sid = _ds(rg, "start_id", where, dtype_kind="int", read=read)
        r = len(sid)
        # A partial mpio store preallocates its rows and marks not-yet-written ones start_id = -1
        # (store-format.md); they are dropped. A complete store has none.
        rows = np.flatnonzero(sid != -1) if not complete else np.arange(r)
        uniq, cnt = np.unique(sid[rows], return_counts=True)
        if np.any(cnt > 1):
            raise AnalysisError(f"store is corrupt: start_id {int(uniq[cnt > 1][0])} appears "
                                f"{int(cnt[cnt > 1][0])} times in {where}")
        if len(rows) and (sid[rows].min() < 0 or sid[rows].max() >= s):
            raise AnalysisError(f"store {where}/start_id refers to starts not in /starts")
        unplanned = np.setdiff1d(sid[rows], planned_ids)
        if len(unplanned):
            raise AnalysisError(f"store {where}: start_id {int(unplanned[0])} is not planned at mu = {mu:g} "
                                "(/design/layer_mu)")
        order = rows[np.argsort(sid[rows], kind="stable")]
        status = _ds(rg, "status", where, dtype_kind="int", length=r, read=read)[order]
        phi = _ds(rg, "phi", where, dtype_kind="float", length=r, read=read)[order]
        phil = _ds(rg, "phi_lattice", where, dtype_kind="float", length=r, read=read)[order] \
            if "phi_lattice" in rg else starts.phi_lattice[sid[order]]
        wrong = np.flatnonzero(phil != starts.phi_lattice[sid[order]])
        if len(wrong):
            raise AnalysisError(f"store {where}: the row of start_id {int(sid[order][wrong[0]])} was not "
                                "sedimented from that start (its phi_lattice differs from /starts): rows "
                                "of another campaign?")
        if load_positions:
            pos = _ds(rg, "positions", where, ndim=3, dtype_kind="float", length=r, read=read)[order]
            if pos.shape[1:] != (lattice.n, 2):
                raise AnalysisError(f"store {where}/positions has shape {pos.shape}, expected "
                                    f"(R, {lattice.n}, 2)")
        else:
            pos = np.zeros((r, 0, 2))
        ok = status == STATUS_SETTLED
        if np.any(~np.isfinite(phi[ok])) or (load_positions and np.any(~np.isfinite(pos[ok]))):
            raise AnalysisError(f"store {where}: settled rows with NaN/inf phi or positions")
        if np.any(ok & ((phi <= 0) | (phi >= 1))):
            raise AnalysisError(f"store {where}: settled rows with phi outside (0, 1)")
        extra = {}
        for key in EXTRA_FIELDS:
            if key in rg:
                extra[key] = _ds(rg, key, where, dtype_kind="float", length=r, read=read)[order]
        if len(order) < planned:
            warnings.append(f"partial campaign: mu = {mu:g} has {len(order)} of {planned} planned runs")
        results[mu] = MuResults(mu, planned, name, sid[order], status, phi, phil, pos, extra)
    if not results:
        raise AnalysisError("store has no /results/mu_* groups yet (campaign not started?)")
    missing = [m for m in job_mus_of(attrs.get("job_toml", "")) if m not in results]
    if missing:
        listed = ", ".join(f"{m:g}" for m in missing)
        if complete:
            raise AnalysisError(f"store is marked complete but has no results for mu = {listed}, which "
                                "its job lists (a /results group deleted?)")
        warnings.append(f"no results yet for mu = {listed} of the job")
    if not complete:
        warnings.insert(0, "campaign is not complete (store attribute complete = false): "
                           "analysing the runs stored so far")
    return Store(path, complete, str(attrs.get("campaign_id", "")), str(attrs.get("job_toml", "")),
                 attrs, lattice, design, starts, dict(sorted(results.items())), width, warnings)
