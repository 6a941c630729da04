import importlib.util

import pytest

ENGINES = ["reference"] + (["compiled"] if importlib.util.find_spec(
    "rvlp_hpc.lattice.compiled") else [])


@pytest.fixture(params=ENGINES)
def engine(request):
    return request.param
