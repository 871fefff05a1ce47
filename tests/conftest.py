from pathlib import Path

import pytest
from hypothesis import settings

# Property tests draw the same examples on every run (CI included): a failure reproduces.
settings.register_profile("autolabel", derandomize=True, deadline=None)
settings.load_profile("autolabel")

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    """The real third-party files beside the project; skip where they are absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present (it travels with CI, not with a clone)")
    return SHARED_DATA
