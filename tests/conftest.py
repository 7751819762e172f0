import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

from ad_arch.testing import System


@pytest.fixture
def system(tmp_path):
    with System(log_dir=tmp_path) as running:
        yield running
