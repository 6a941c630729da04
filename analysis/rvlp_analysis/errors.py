"""User-facing errors of the analysis package.

The analysis never imports rvlp_hpc, so it has its own error class; `rvlp-analyze` prints it as
one line (`rvlp-analyze: error: ...`) and exits 2, without a traceback.
"""


class AnalysisError(Exception):
    """Bad input from the user (a file that is not a store, a corrupt store, bad flags)."""


class AnalysisWarning(UserWarning):
    """Something the user should know but that does not stop the analysis (e.g. a partial campaign)."""


class AnalysisNote(AnalysisWarning):
    """A limitation of the input that is expected, not a fault (a demo-size campaign); printed as a note."""
