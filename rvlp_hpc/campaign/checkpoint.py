"""checkpoint/: a campaign's private resume state, every file stamped with its campaign id.

Files are JSON (or HDF5 for ``static.h5``), written to a temporary name and renamed, so a kill
leaves the old or the new version, never a torn one. A file that cannot be read is recomputed;
a file of another campaign is refused (``check_owned``) before anything is written.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import h5py

from rvlp_hpc.campaign.progress import write_json_atomic
from rvlp_hpc.campaign.store import check_shard_owner
from rvlp_hpc.errors import UserError


class Checkpoints:
    def __init__(self, run_dir: Path, campaign_id: str, interval: float):
        self.run_dir, self.campaign_id, self.interval = Path(run_dir), campaign_id, interval
        self.dir = self.run_dir / "checkpoint"
        self._last = 0.0

    def path(self, name: str) -> Path:
        return self.dir / name

    def load(self, name: str) -> dict | None:
        """The saved dict, or None if absent, unreadable or not a dict."""
        try:
            data = json.loads(self.path(name).read_text())
        except (OSError, ValueError):
            return None
        return data if isinstance(data, dict) else None

    def save(self, name: str, data: dict) -> None:
        write_json_atomic(self.path(name), {"campaign_id": self.campaign_id, **data})

    def due(self) -> bool:
        """True once every `interval` seconds (and at the first call)."""
        now = time.time()
        if now - self._last >= self.interval:
            self._last = now
            return True
        return False

    def check_owned(self) -> None:
        """Every checkpoint, shard and store carries the campaign id: one copied in from another
        campaign is refused (a missing id, as in an unreadable file, only means recomputing; a
        shard without one is refused)."""
        def owner_h5(path):
            try:
                with h5py.File(path, "r") as f:
                    return f.attrs.get("campaign_id")
            except Exception:  # noqa: BLE001 - unreadable: rewritten from the stratum checkpoints
                return None

        names = ["lattice.json", "progress.json"] + \
            [f"starts/{p.name}" for p in sorted((self.dir / "starts").glob("stratum-*.json"))]
        found = [(self.path(n), (self.load(n) or {}).get("campaign_id")) for n in names]
        for path in (self.path("static.h5"), self.run_dir / "store.h5"):
            if path.is_file():
                found.append((path, owner_h5(path)))
        for path, owner in found:
            if owner is not None and owner != self.campaign_id:
                raise UserError(f"{path} belongs to campaign {owner}, this run directory holds campaign "
                                f"{self.campaign_id}; move it out of {path.parent}")
        for shard in sorted((self.run_dir / "shards").glob("rank-*.h5")):
            check_shard_owner(shard, self.campaign_id, self.run_dir)
