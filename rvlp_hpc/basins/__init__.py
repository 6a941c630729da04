"""rvlp_hpc.basins — basin sizes of sedimented minima measured directly, without enumerating them.

The basin of a minimum m is the set of stable lattice configurations whose sedimentation ends in m
(the analysis' dedup criterion, periodic Hausdorff distance < delta = D/5). `estimate_basin` walks
over lattice configurations constrained to the basin and to nested balls of transport distance
around a reference start and multiplies the measured ratios (Xu, Frenkel & Liu, PRL 106, 245502
(2011), with the harmonic restraint replaced by hard balls). docs/analysis.md, "Basin sizes".
"""
from rvlp_hpc.basins.walk import (BasinEstimate, DemBasin, LookupBasin, Moves, SoftEstimate,  # noqa: F401
                                  WalkParams, estimate_basin, estimate_basin_soft, move_offsets,
                                  transport_distance)
from rvlp_hpc.basins.census import basin_components, same_minimum  # noqa: F401
