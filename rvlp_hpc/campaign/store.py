"""The campaign store (docs/store-format.md) and its two parallel backends.

One interface, two interchangeable modes, in the manner of Dedalus' file handlers:

* ``ShardsBackend`` — every rank appends its results to ``shards/rank-NNNN.h5`` (serial h5py, the
  PyPI wheel); rank 0 publishes ``store.h5``, whose ``/results`` datasets are HDF5 virtual datasets
  stitching the committed rows of every shard.
* ``MpioBackend`` — one shared ``store.h5`` opened by all ranks with ``driver='mpio'`` (needs an
  h5py built against parallel HDF5). Rank 0 lays the file out serially (all metadata), so the
  ranks only ever do independent raw-data writes into preallocated rows: row i of a μ group
  belongs to the i-th start planned at that μ (start i when every start is), and its
  ``start_id`` is written last, as the commit mark.

Either way each result is written by the rank that computed it, readers open ``store.h5`` with
serial h5py and see the same layout, and a ``kill -9`` at any moment leaves every committed row
readable: shards commit the rows of a work unit by flushing them and then raising the group attribute
``rows``; rows beyond ``rows`` (a write cut short) are trimmed on resume. A shard that cannot be read back
is reported, moved aside and its units are recomputed.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import h5py
import numpy as np

from rvlp_hpc import storeformat as fmt
from rvlp_hpc.campaign import faults
from rvlp_hpc.errors import UserError

def mpio_available() -> bool:
    return bool(h5py.get_config().mpi)


def _set_group_attrs(group, mu, planned):
    group.attrs["mu"] = float(mu)
    group.attrs["planned"] = len(planned)
    group.attrs["status_names"] = ", ".join(f"{i} {s}" for i, s in enumerate(fmt.STATUS_NAMES))


def write_root_attrs(f, attrs: dict, complete: bool):
    for key, value in attrs.items():
        f.attrs[key] = value
    f.attrs["complete"] = bool(complete)


def copy_static(static_path: Path, f):
    with h5py.File(static_path, "r") as src:
        for name in fmt.SHARED_GROUPS:
            if name in src:
                src.copy(src[name], f, name=name)


SPACE_MARGIN = 256 << 10      # bytes kept free for HDF5 metadata and the published store.h5


def check_shard_owner(path: Path, campaign_id: str, run_dir: Path):
    """A shard of another campaign is refused (not recomputed over: it is somebody's data)."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            kind, owner = f.attrs.get("format"), f.attrs.get("campaign_id")
    except Exception:  # noqa: BLE001 - unreadable: recovery reports it as corrupt
        return
    if kind == fmt.SHARD and owner != campaign_id:
        what = f"belongs to campaign {owner}" if owner is not None else "carries no campaign id"
        raise UserError(f"shard {Path(path).relative_to(run_dir)} {what}, this run directory holds "
                        f"campaign {campaign_id}; move it out of {Path(path).parent}")


def _atomic_path(path: Path) -> Path:
    return path.with_name(path.name + f".{os.getpid()}.tmp")


class StoreBackend:
    """Interface. Rank 0 calls recover/prepare/committed/checkpoint/publish; every rank calls
    open/write_rows/close. What differs between the modes stays in here: the campaign never asks
    which one it has. `planned` is {μ: the sorted start ids sedimented at it} (storeformat.read_planned)."""

    name = "?"
    # whether a process that computes rows without MPI (rank 0's local worker) writes them itself
    # (True) or hands them to rank 0's `committed` (False)
    worker_writes_own_rows = False

    def __init__(self, run_dir: Path, comm, n_disks: int, campaign_id: str, log=print, rank=None):
        self.run_dir, self.comm, self.n, self.log = Path(run_dir), comm, n_disks, log
        self.campaign_id = str(campaign_id)     # every file written carries it; readers check it
        self.rank = comm.Get_rank() if comm is not None else int(rank)
        self.fields = fmt.result_fields(n_disks)
        self.row_bytes = sum(np.dtype(dt).itemsize * int(np.prod(shape)) for _, dt, shape in self.fields)

    @property
    def store_path(self) -> Path:
        return self.run_dir / "store.h5"

    def recover(self, mus, planned) -> dict[float, set[int]]:  # rank 0, before anybody writes
        raise NotImplementedError

    def prepare(self, static_path, mus, planned, root_attrs):  # rank 0, before anybody writes
        raise NotImplementedError

    def open(self, mus, writer=True):                           # every rank (collective for mpio)
        """`writer=False`: this process writes no rows itself (rank 0 with a local worker)."""
        raise NotImplementedError

    def write_rows(self, mu, rows: list[dict]):                # the process that computed them
        """Commit the rows of one work unit; returns what rank 0's `committed` needs."""
        raise NotImplementedError

    def close(self):
        raise NotImplementedError

    def committed(self, mu, payload):                           # rank 0, per finished unit
        """`payload`: what the unit's worker returned — write_rows' report, or the rows
        themselves from a worker that does not write its own."""
        raise NotImplementedError

    def checkpoint(self):                                       # rank 0, every checkpoint_interval
        pass

    def publish(self, complete: bool):                          # rank 0, when store.h5 is free
        raise NotImplementedError


# -- shards --------------------------------------------------------------------------------------
class ShardsBackend(StoreBackend):
    name = "shards"
    worker_writes_own_rows = True       # rank 0's local worker appends to rank 0's shard
    CHUNK_ROWS = 64

    def shard_path(self, rank: int) -> Path:
        return self.run_dir / "shards" / f"rank-{rank:04d}.h5"

    def _shards(self):
        d = self.run_dir / "shards"
        return sorted(d.glob("rank-*.h5")) if d.is_dir() else []

    def recover(self, mus, planned):
        """Validate every shard, trim uncommitted rows, set aside unreadable shards."""
        self.rows = {}                 # (shard file name, mu) -> committed rows
        done = {float(m): set() for m in mus}
        for path in self._shards():     # their owners were checked before anything was written
            try:
                found = self._validate(path, planned)
            except Exception as exc:   # noqa: BLE001 - any failure to read back means corrupt
                aside = path.with_name(path.name + f".corrupt-{int(time.time())}")
                os.replace(path, aside)
                self.log(f"WARNING: shard {path.relative_to(self.run_dir)} is truncated or corrupt "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
                         f"moved to {aside.name}, its units will be recomputed")
                continue
            for mu, ids in found.items():
                if mu not in done:
                    done[mu] = set()
                dup = done[mu].intersection(ids)
                if dup:
                    raise UserError(f"store: start {min(dup)} of {fmt.mu_group(mu)} is in two shards; "
                                    "the run directory was modified by hand")
                done[mu].update(ids)
                self.rows[(path.name, mu)] = len(ids)
        return done

    def _validate(self, path: Path, planned: dict) -> dict[float, list[int]]:
        out = {}
        with h5py.File(path, "r+") as f:
            if f.attrs.get("format") != fmt.SHARD:
                raise ValueError("not an rvlp shard")
            for name, group in f["results"].items():
                mu = float(group.attrs["mu"])
                rows = int(group.attrs["rows"])
                for fname, dtype, shape in self.fields:
                    ds = group[fname]
                    if ds.shape[1:] != shape or ds.shape[0] < rows:
                        raise ValueError(f"{name}/{fname} has shape {ds.shape}, {rows} rows committed")
                    data = ds[:rows]           # read everything back: catches truncation
                    if fname == "start_id":
                        ids = [int(s) for s in data]
                if len(set(ids)) != len(ids) or (mu in planned and not np.isin(ids, planned[mu]).all()):
                    raise ValueError(f"{name}/start_id holds duplicate ids or ids not planned at this mu")
                for fname, _, _ in self.fields:   # drop the rows of a write cut short
                    if group[fname].shape[0] > rows:
                        group[fname].resize(rows, axis=0)
                out[mu] = ids
        return out

    def prepare(self, static_path, mus, planned, root_attrs):
        self.static_path, self.mus, self.planned, self.root_attrs = static_path, list(mus), planned, root_attrs
        (self.run_dir / "shards").mkdir(exist_ok=True)
        self.publish(complete=False)    # the recovered rows are readable at once

    def open(self, mus, writer=True):
        if not writer:
            return
        path = self.shard_path(self.rank)
        path.parent.mkdir(parents=True, exist_ok=True)
        # no HDF5 file lock: readers of store.h5 may read the committed rows while the run goes on
        self.file = h5py.File(path, "a", locking=False)
        self.file.attrs["format"] = fmt.SHARD
        self.file.attrs["campaign_id"] = self.campaign_id
        results = self.file.require_group("results")
        self.groups = {}
        for mu in mus:
            g = results.require_group(fmt.mu_group(mu))
            if "rows" not in g.attrs:
                g.attrs["mu"] = float(mu)
                for fname, dtype, shape in self.fields:
                    g.create_dataset(fname, shape=(0, *shape), maxshape=(None, *shape), dtype=dtype,
                                     chunks=(self.CHUNK_ROWS, *shape))
                g.attrs["rows"] = 0
            self.groups[float(mu)] = g
        self.file.flush()

    def write_rows(self, mu, rows: list[dict]):
        """Append the rows of one work unit and commit them together."""
        self._check_space(len(rows))
        g = self.groups[float(mu)]
        r, k = int(g.attrs["rows"]), len(rows)
        for fname, dtype, shape in self.fields:
            ds = g[fname]
            ds.resize(r + k, axis=0)
            ds[r:r + k] = np.array([row[fname] for row in rows], dtype=dtype).reshape(k, *shape)
        self.file.flush()               # the rows' data is in the file ...
        faults.point("sediment.row_written", self.rank)
        g.attrs["rows"] = r + k         # ... before the commit mark
        self.file.flush()
        return (self.shard_path(self.rank).name, float(mu), r + k)

    def _check_space(self, n_rows: int):
        """HDF5 may crash, not raise, when the disk fills inside a write: refuse the write before,
        while every committed row is safe, with room for the rows, their chunks and metadata."""
        need = SPACE_MARGIN + 4 * self.CHUNK_ROWS * self.row_bytes * max(1, n_rows)
        st = os.statvfs(self.shard_path(self.rank).parent)
        free = st.f_bavail * st.f_frsize
        if free < need:
            raise UserError(f"disk full: {self.shard_path(self.rank).parent} has {free >> 10} KiB free, a work "
                            f"unit needs about {need >> 10} KiB; every committed row is safe: free space "
                            "and run rvlp run again to resume")

    def close(self):
        if getattr(self, "file", None) is not None:
            self.file.close()
            self.file = None

    def committed(self, mu, payload):
        shard, mu, rows = payload       # write_rows' report: the shard's committed row count
        self.rows[(shard, mu)] = max(rows, self.rows.get((shard, mu), 0))

    def checkpoint(self):
        self.publish(complete=False)
        faults.point("store.published", self.rank)

    def publish(self, complete):
        tmp = _atomic_path(self.store_path)
        with h5py.File(tmp, "w") as f:
            write_root_attrs(f, self.root_attrs, complete)
            copy_static(self.static_path, f)
            results = f.create_group("results")
            shards = sorted({s for s, _ in self.rows})
            for mu in self.mus:
                g = results.create_group(fmt.mu_group(mu))
                _set_group_attrs(g, mu, self.planned[float(mu)])
                parts = [(s, self.rows[(s, float(mu))]) for s in shards if self.rows.get((s, float(mu)), 0)]
                total = sum(r for _, r in parts)
                for fname, dtype, shape in self.fields:
                    if total == 0:
                        g.create_dataset(fname, shape=(0, *shape), dtype=dtype)
                        continue
                    _virtual_dataset(g, fname, dtype, shape, total,
                                     [(f"shards/{shard}", f"results/{fmt.mu_group(mu)}/{fname}", rows)
                                      for shard, rows in parts])
        os.replace(tmp, self.store_path)


def _virtual_dataset(group, name, dtype, shape, total, sources):
    """`group[name]`: a virtual dataset of `total` rows stitching, in order, the first `rows` rows
    of each source (file path relative to the store, dataset path, rows).

    What h5py.VirtualLayout does, through the low-level API: its VirtualSource slicing deep-copies
    the source each time, 0.4 ms of CPU, which at 1024 shards x 13 fields x 4 mu made one publish
    take ~30 s (benchmarks/bench_store_shards.py)."""
    from h5py import h5d, h5p, h5s, h5t
    dcpl = h5p.create(h5p.DATASET_CREATE)
    vspace = h5s.create_simple((total, *shape))
    zeros, off = (0,) * len(shape), 0
    for path, dataset, rows in sources:
        vspace.select_hyperslab((off, *zeros), (rows, *shape))
        # the source's first `rows` rows as a hyperslab: a "select all" source is re-read as all of
        # the shard's rows, so store.h5 became unreadable ("src and dest dataspaces have different
        # number of elements selected") as soon as a shard committed rows after the publish
        src = h5s.create_simple((rows, *shape))
        src.select_hyperslab((0, *zeros), (rows, *shape))
        dcpl.set_virtual(vspace, path.encode(), dataset.encode(), src)
        off += rows
    vspace.select_all()
    h5d.create(group.id, name.encode(), h5t.py_create(np.dtype(dtype), logical=True), vspace, dcpl=dcpl).close()


# -- mpio ----------------------------------------------------------------------------------------
class MpioBackend(StoreBackend):
    name = "mpio"

    def recover(self, mus, planned):
        done = {float(m): set() for m in mus}
        if not self.store_path.exists():
            return done
        try:
            with h5py.File(self.store_path, "r") as f:
                if f.attrs.get("format") != fmt.STORE:
                    raise ValueError("not an rvlp store")
                for name, g in f["results"].items():
                    ids = g["start_id"][()]
                    for fname, _, _ in self.fields:
                        g[fname][()]               # read everything back: catches truncation
                    ids = ids[ids >= 0]
                    done[float(g.attrs["mu"])] = set(int(s) for s in ids)
        except Exception as exc:  # noqa: BLE001
            aside = self.store_path.with_name(f"store.h5.corrupt-{int(time.time())}")
            os.replace(self.store_path, aside)
            self.log(f"WARNING: store.h5 is truncated or corrupt ({type(exc).__name__}); moved to "
                     f"{aside.name}, its units will be recomputed")
            return {float(m): set() for m in mus}
        return done

    def prepare(self, static_path, mus, planned, root_attrs):
        """Lay out (or extend) store.h5 serially: every later parallel access is raw data only."""
        self.static_path, self.mus, self.planned, self.root_attrs = static_path, list(mus), planned, root_attrs
        with h5py.File(self.store_path, "a") as f:
            write_root_attrs(f, root_attrs, complete=False)
            for name in fmt.SHARED_GROUPS:
                if name in f:
                    del f[name]
            copy_static(static_path, f)
            results = f.require_group("results")
            for mu in mus:
                g = results.require_group(fmt.mu_group(mu))
                rows = len(planned[float(mu)])
                _set_group_attrs(g, mu, planned[float(mu)])
                for fname, dtype, shape in self.fields:
                    old = g.get(fname)
                    if old is not None and old.shape[0] == rows:
                        continue
                    # contiguous and fully allocated (written with fill) so that parallel
                    # independent writes never allocate; extended by copy when starts are added
                    # (a μ's planned ids only gain larger ones: the old rows keep their places)
                    fill = -1 if fname == "start_id" else 0
                    data = np.full((rows, *shape), fill, dtype=dtype)
                    if old is not None:
                        data[:old.shape[0]] = old[()]
                        del g[fname]
                    g.create_dataset(fname, data=data)

    def open(self, mus, writer=True):
        # collective, also without rows of its own: rank 0 writes its local worker's rows
        self.file = h5py.File(self.store_path, "r+", driver="mpio", comm=self.comm)
        self.groups = {float(m): self.file["results"][fmt.mu_group(m)] for m in mus}
        self.planned_ids = fmt.read_planned(self.file, mus)     # row i of a μ: its i-th planned start

    def write_rows(self, mu, rows: list[dict]):
        g, ids = self.groups[float(mu)], self.planned_ids[float(mu)]
        for row in rows:
            s = int(row["start_id"])
            i = int(np.searchsorted(ids, s))
            if i == len(ids) or ids[i] != s:
                raise RuntimeError(f"start {s} is not planned at mu = {mu:g}")
            for fname, _, _ in self.fields:
                if fname == "start_id":
                    faults.point("sediment.row_written", self.rank)
                g[fname][i] = row[fname]   # start_id last: the commit mark
        return None

    def committed(self, mu, payload):
        if payload:                     # rows of rank 0's local worker, which has no MPI
            self.write_rows(mu, payload)
            faults.point("sediment.committed", self.rank)

    def close(self):
        if getattr(self, "file", None) is not None:
            self.file.close()          # collective
            self.file = None

    def publish(self, complete):
        if complete:
            with h5py.File(self.store_path, "r+") as f:
                f.attrs["complete"] = True


def make_backend(name: str, run_dir, comm, n_disks, campaign_id, log=print) -> StoreBackend:
    cls = MpioBackend if resolve_backend_name(name) == "mpio" else ShardsBackend
    return cls(run_dir, comm, n_disks, campaign_id, log)


def make_worker_writer(name: str, run_dir, n_disks, campaign_id, rank: int) -> StoreBackend:
    """The writer of a process outside MPI (rank 0's local worker), for a backend whose workers
    write their own rows (`worker_writes_own_rows`)."""
    if name != "shards":
        raise ValueError(f"the {name} backend takes the rows of a worker outside MPI through rank 0")
    return ShardsBackend(run_dir, None, n_disks, campaign_id, rank=rank)


def resolve_backend_name(name: str) -> str:
    if name == "auto":
        return "mpio" if mpio_available() else "shards"
    if name == "mpio" and not mpio_available():
        raise UserError("run.backend = \"mpio\" needs h5py built with parallel HDF5 "
                        "(h5py.get_config().mpi is False); use backend = \"shards\" or \"auto\"")
    return name
