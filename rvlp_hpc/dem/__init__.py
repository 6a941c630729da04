"""rvlp_hpc.dem -- Numba DEM of frictional disks under gravity (Silbert et al. 2001 contact model).

    from rvlp_hpc.dem import ContactModel, SettleParams, settle
    res = settle(positions, ContactModel(mu=1.0), width=4.0)
    res.status, res.phi, res.mu_min
"""
from rvlp_hpc.dem.model import MOMENT_OF_INERTIA, ContactModel, SettleParams
from rvlp_hpc.dem.sediment import (STATUS_NAMES, Certificate, Contacts, SettleResult, certify, mu_min_of, trajectory,
                                 perturbation_test, phi_of, settle)

__all__ = ["ContactModel", "SettleParams", "SettleResult", "Contacts", "Certificate", "settle", "trajectory", "certify",
           "perturbation_test", "mu_min_of", "phi_of", "STATUS_NAMES", "MOMENT_OF_INERTIA"]
