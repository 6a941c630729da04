"""rvlp_hpc.growth: very loose mechanically stable packs of any size by bridge growth.

Hard disks with (by default) infinite friction are added on top of a bed on a flat floor, one at a
time (n = 1) or as two-disk bridges (n = 2), each move accepted only if statics says it stands
(see statics.py and docs/growth.md).  ``relax`` then settles a grown pack with the DEM and reports
the compaction and the minimum friction that holds it.
"""
from rvlp_hpc.growth.params import Band, GrowthParams
from rvlp_hpc.growth.pack import Pack, band_limits, band_phi, grow, phi_h

__all__ = ["Band", "GrowthParams", "Pack", "band_limits", "band_phi", "grow", "phi_h"]
