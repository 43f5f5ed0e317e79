import os
from pathlib import Path

import pytest

os.environ.setdefault("CROSSLOCO_VERBOSE", "")
REPO = Path(__file__).resolve().parent.parent
# The official URDF lives in the shared folder beside the checkout; CI has it at the same place.
URDF = Path(os.environ.get("CROSSLOCO_URDF", REPO.parent / "shared/assets/aliengo/unitree_ros/robots/aliengo_description/urdf/aliengo.urdf"))
ASSET = REPO / "assets" / "aliengo.usda"


@pytest.fixture(scope="session")
def urdf_path():
    if not URDF.is_file():
        pytest.fail(f"official Aliengo URDF not found at {URDF} (set CROSSLOCO_URDF)")
    return URDF
