"""rvlp_hpc.export -- configurations out to the tools granular physicists use (docs/export.md).

    rvlp export starts.h5 --index 3 --out start.xyz              # extended XYZ (OVITO, ASE)
    rvlp export runs/demo --start-id 7 --mu 1 --out min.xyz      # a campaign minimum
    rvlp export minimum.h5 --row 0 --start --out sed.data        # LAMMPS data file + deck sed.in

Sources are read through the existing readers (rvlp_hpc.dem.io, rvlp_hpc.growth.store, the
store layout of docs/store-format.md) into one `Configuration`; writers turn it into text.
"""
from rvlp_hpc.export.extxyz import extxyz_texts
from rvlp_hpc.export.lammps import lammps_texts
from rvlp_hpc.export.sources import Configuration, contact_network, coordination, read_configuration

__all__ = ["Configuration", "read_configuration", "contact_network", "coordination", "extxyz_texts",
           "lammps_texts"]
