import os
from pathlib import Path

import pytest
import torch

os.environ.setdefault("CROSSLOCO_VERBOSE", "")
# Selenium Manager (which downloads drivers and sends usage statistics) never runs: the browser tests pass
# chromedriver's path themselves, and this turns the statistics off should anything start it
os.environ["SE_AVOID_STATS"] = "true"
# Under pytest-xdist each worker (and the processes its tests start) gets its share of the cores, so that
# torch's thread pools do not oversubscribe the machine
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _WORKERS > 1:
    _share = max(1, (os.cpu_count() or 1) // _WORKERS)
    os.environ.setdefault("OMP_NUM_THREADS", str(_share))
    torch.set_num_threads(min(torch.get_num_threads(), _share))
REPO = Path(__file__).resolve().parent.parent
# The official URDF, shipped unchanged in assets/urdf (assets/urdf/README.md)
URDF = Path(os.environ.get("CROSSLOCO_URDF", REPO / "assets/urdf/aliengo/unitree_ros/robots/aliengo_description/urdf/aliengo.urdf"))
ASSET = REPO / "assets" / "aliengo.usda"


@pytest.fixture(scope="session")
def urdf_path():
    if not URDF.is_file():
        pytest.fail(f"official Aliengo URDF not found at {URDF} (set CROSSLOCO_URDF)")
    return URDF


@pytest.fixture(scope="module")
def one_torch_thread():
    """Small networks run fastest on one thread, and do not fight a parallel test run for cores."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
