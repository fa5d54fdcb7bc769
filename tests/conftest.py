import numpy as np
import pytest


@pytest.fixture(autouse=True)
def _strict_floating_point():
    """Turn silent NaN/overflow into errors inside every test."""
    old = np.seterr(all="raise", under="ignore")
    yield
    np.seterr(**old)
