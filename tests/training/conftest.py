import pytest
from train_helpers import TINY


@pytest.fixture
def tiny():
    return list(TINY)
