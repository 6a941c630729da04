"""The file formats of rvlp-hpc, owned in one place (layout: docs/store-format.md).

Every file the simulation writes — a starts file (`rvlp lattice sample`), a ``minimum.h5``
(`rvlp dem settle`), a pack (`rvlp grow`), the campaign store and its shards — takes its format
name and version, its units line, the status codes of a sedimentation and the shared groups
(``/lattice``, ``/design``, ``/starts``, ``/dem``) from here. The analysis package keeps its own,
independent reader (it never imports the simulation); a test opens real campaign stores with it.

Strings are written as fixed-length ASCII, the one string type parallel HDF5 can write; read them
with ``ds.asstr()[()]``.
"""
from __future__ import annotations

import functools
import math
import os
import subprocess

import numpy as np

FORMAT_VERSION = 1
STORE, SHARD, STARTS, MINIMUM, PACK = ("rvlp-store", "rvlp-store-shard", "rvlp-starts",
                                       "rvlp-dem-minimum", "rvlp-pack")
UNITS = "length D (disk diameter), mass m (disk mass), g = 1, time tau = sqrt(D/g), force mg"
STATUS_NAMES = ("settled", "step_limit", "unstable")      # the int8 status code is the index
STATUS_CODE = {name: i for i, name in enumerate(STATUS_NAMES)}
SHARED_GROUPS = ("lattice", "design", "starts", "dem")    # the fixed part of a campaign store


@functools.cache
def git_revision() -> str:
    """HEAD of the checkout this code runs from (``-dirty`` if tracked files changed), or "unknown"."""
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                             timeout=5)
        rev = out.stdout.strip()
        if out.returncode == 0 and rev:
            dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                                   capture_output=True, text=True, timeout=5).stdout.strip()
            return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return "unknown"


def root_attrs(fmt: str, **extra) -> dict:
    """The root attributes every file starts with (format, version, units, provenance) + `extra`."""
    from rvlp_hpc import __version__
    return {"format": fmt, "format_version": FORMAT_VERSION, "units": UNITS,
            "software_version": __version__, "git_revision": git_revision(), **extra}


def fixed_strings(values) -> np.ndarray:
    """Decimal strings as fixed-length ASCII (parallel HDF5 cannot write variable-length data)."""
    values = [str(v) for v in values]
    width = max([1] + [len(v) for v in values])
    return np.array(values, dtype=f"S{width}")


def mu_group(mu: float) -> str:
    return "mu_" + repr(float(mu))


def result_fields(n: int):
    """(name, dtype, per-row shape) of every /results/mu_* dataset of a store, in writing order.

    `start_id` comes last: in the mpio backend it is the row's commit mark.
    """
    return [("status", np.int8, ()), ("phi", np.float64, ()), ("phi_lattice", np.float64, ()),
            ("positions", np.float64, (n, 2)), ("angles", np.float64, (n,)),
            ("steps", np.int64, ()), ("sim_time", np.float64, ()), ("wall_time", np.float64, ()),
            ("mu_min", np.float64, ()), ("coordination", np.float64, ()),
            ("max_force_residual", np.float64, ()), ("sliding_fraction", np.float64, ()),
            ("start_id", np.int64, ())]


def result_row(start_id: int, phi_lattice: float, res) -> dict:
    """The store row of one sedimentation (`res` a rvlp_hpc.dem.SettleResult)."""
    row = {name: getattr(res, name) for name, _, _ in result_fields(0)
           if name not in ("start_id", "status", "phi_lattice")}
    return {**row, "start_id": start_id, "status": STATUS_CODE[res.status], "phi_lattice": phi_lattice}


# -- the volume fraction every file records ---------------------------------------------------------
def phi_of_height(n, width, h):
    """φ = N·π/4 / (width·h) for N disks of D = 1 filling a height h of a box `width` wide."""
    return n * math.pi / 4.0 / (width * h)


def phi_h2y(positions, width: float) -> float:
    """The project's φ: h = 2⟨y⟩ of the disk centres (docs/architecture.md), so E = ½ N m g h."""
    positions = np.asarray(positions)
    return float(phi_of_height(positions.shape[0], width, 2.0 * float(np.mean(positions[:, 1]))))


# -- the shared groups ---------------------------------------------------------------------------
def write_lattice_group(f, model, height_sum, counts) -> None:
    """`/lattice`: the model's parameters and its exact histogram Ω_L(S) (`counts` Python ints)."""
    g = f.create_group("lattice")
    for key, value in model.as_dict().items():
        g.attrs[key] = value
    g.attrs["total"] = str(sum(int(c) for c in counts))
    hs = np.asarray(height_sum, dtype=np.int64)
    g.create_dataset("height_sum", data=hs)
    g.create_dataset("phi", data=np.asarray(model.phi(hs), dtype=float).reshape(-1))
    g.create_dataset("count", data=np.array([float(c) for c in counts]))
    g.create_dataset("count_exact", data=fixed_strings(counts))


DRAW_SCHEME = ("uniform without replacement within each stratum, from the stream "
               "SeedSequence(seed, spawn_key=(1, stratum)); the first n draws of a stratum are the same "
               "for every n")
START_ORDER = ("start ids layer by layer (row l of allocation: cumulative starts per stratum after "
               "session l), within a layer draw-major (draw j of every stratum, then j + 1)")


def mu_allocations(layers, layer_mu) -> np.ndarray:
    """[μ, layer, stratum]: the cumulative starts per stratum sedimented at each μ after each
    session, from the cumulative `layers` [L, K] and `layer_mu` [L, M] (layer l at μ m)."""
    layers = np.asarray(layers, dtype=np.int64)
    added = np.diff(layers, axis=0, prepend=0)
    at = np.asarray(layer_mu, dtype=bool)
    return np.cumsum(added[None, :, :] * at.T[:, :, None], axis=1)


def layer_start_ids(layers) -> np.ndarray:
    """[L + 1]: the first start id of every layer (the ids of layer l are the range between l and
    l + 1: start ids are layer-major, START_ORDER)."""
    layers = np.asarray(layers, dtype=np.int64)
    return np.concatenate([[0], np.cumsum(np.diff(layers, axis=0, prepend=0).sum(axis=1))])


def planned_start_ids(layers, layer_mu) -> list[np.ndarray]:
    """Per μ (columns of `layer_mu`), the sorted start ids sedimented at it."""
    bounds, at = layer_start_ids(layers), np.asarray(layer_mu, dtype=bool)
    return [np.concatenate([np.arange(bounds[l], bounds[l + 1], dtype=np.int64)
                            for l in np.flatnonzero(at[:, m])] or [np.zeros(0, np.int64)])
            for m in range(at.shape[1])]


def read_planned(f, mus) -> dict[float, np.ndarray]:
    """{μ: sorted start ids planned at it} from the `/design` and `/starts` of `f` (a store or
    checkpoint/static.h5). Files written before extensions could skip a μ (no `/design/mu`) plan
    every start at every μ; a μ the file does not list yet (a session that appended it was stopped
    before it rewrote the file) gets the layers sedimented at every μ listed."""
    n = int(f["starts/start_id"].shape[0])
    g = f["design"]
    if "mu" not in g or "layer_mu" not in g:
        return {float(m): np.arange(n, dtype=np.int64) for m in mus}
    listed = [float(m) for m in g["mu"][()]]
    layers, at = g["allocation"][()], g["layer_mu"][()].astype(bool)
    ids = dict(zip(listed, planned_start_ids(layers, at)))
    plain = planned_start_ids(layers, at.all(axis=1, keepdims=True))[0]
    return {float(m): ids.get(float(m), plain) for m in mus}


def write_design_group(f, *, seed: int, s_lo, s_hi, n_starts, population,
                       starts_per_stratum=None, allocation=None, mus=None, layer_mu=None) -> None:
    """`/design`: strata of height sums, each sampled uniformly without replacement; the inclusion
    probability of a configuration of stratum k is n_starts[k] / population[k] exactly.
    `allocation`: the cumulative starts per stratum after each session (default: one, n_starts).
    `mus`, `layer_mu` [L, M] (default: every layer at every μ): which sessions' starts each μ
    sediments, recorded with each μ's cumulative allocation and inclusion probabilities."""
    g = f.create_group("design")
    g.attrs["kind"] = "stratified-height-sum"
    g.attrs["seed"] = int(seed)
    g.attrs["replacement"] = False
    g.attrs["draw_scheme"] = DRAW_SCHEME
    g.attrs["start_order"] = START_ORDER
    if isinstance(starts_per_stratum, int):      # one number for every stratum (before the caps)
        g.attrs["starts_per_stratum"] = int(starts_per_stratum)
    layers = np.asarray([n_starts] if allocation is None else allocation, dtype=np.int64).reshape(-1, len(s_lo))
    if not np.array_equal(layers[-1], np.asarray(n_starts, dtype=np.int64)):
        raise ValueError("the last allocation layer must be n_starts")
    g.create_dataset("allocation", data=layers)
    g.create_dataset("inclusion_probability",
                     data=np.array([int(n) / int(p) for n, p in zip(n_starts, population)], dtype=np.float64))
    g.create_dataset("stratum", data=np.arange(len(s_lo), dtype=np.int64))
    g.create_dataset("s_lo", data=np.asarray(s_lo, dtype=np.int64))
    g.create_dataset("s_hi", data=np.asarray(s_hi, dtype=np.int64))
    g.create_dataset("n_starts", data=np.asarray(n_starts, dtype=np.int64))
    g.create_dataset("population", data=np.array([float(p) for p in population]))
    g.create_dataset("population_exact", data=fixed_strings([int(p) for p in population]))
    if mus is not None:
        at = np.ones((len(layers), len(mus)), bool) if layer_mu is None else np.asarray(layer_mu, bool)
        if at.shape != (len(layers), len(mus)):
            raise ValueError("layer_mu must have one row per allocation layer and one column per mu")
        per_mu = mu_allocations(layers, at)
        g.create_dataset("mu", data=np.asarray(mus, dtype=np.float64))
        g.create_dataset("layer_mu", data=at.astype(np.int8))
        g.create_dataset("allocation_mu", data=per_mu)
        g.create_dataset("inclusion_probability_mu",
                         data=per_mu[:, -1, :] / np.array([float(p) for p in population])[None, :])


def write_starts_group(f, model, sites_list, ranks, strata=None) -> None:
    """`/starts`: positions (in D), exact lattice ranks, S and φ' of each start."""
    sites = np.asarray(sites_list, dtype=np.int64).reshape(-1, model.n, 2)
    if len(ranks) != len(sites):
        raise ValueError("one rank per configuration")
    n = len(sites)
    hs = sites[:, :, 1].sum(axis=1).astype(np.int64)
    g = f.create_group("starts")
    g.create_dataset("start_id", data=np.arange(n, dtype=np.int64))
    g.create_dataset("stratum", data=np.zeros(n, np.int64) if strata is None
                     else np.asarray(strata, dtype=np.int64))
    g.create_dataset("lattice_rank", data=fixed_strings([int(r) for r in ranks]))
    g.create_dataset("height_sum", data=hs)
    g.create_dataset("phi_lattice", data=np.asarray(model.phi(hs), dtype=float).reshape(n))
    pos = np.stack([model.positions(c) for c in sites]) if n else np.zeros((0, model.n, 2))
    g.create_dataset("positions", data=pos.astype(np.float64))


def write_dem_group(f, contact, settle, width: float, moment_of_inertia: float) -> None:
    """`/dem`: the contact model (all but μ, which the results groups carry) and the settle rules."""
    g = f.create_group("dem")
    for key, value in contact.as_attrs().items():
        if key != "mu":
            g.attrs[key] = value
    for key, value in settle.as_attrs().items():
        g.attrs[key] = value
    g.attrs["width"] = float(width)
    g.attrs["moment_of_inertia"] = moment_of_inertia
