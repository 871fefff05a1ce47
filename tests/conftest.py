from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    """The real third-party files beside the project; skip where they are absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present (it travels with CI, not with a clone)")
    return SHARED_DATA
