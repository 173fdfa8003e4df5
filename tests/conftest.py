"""Shared fixtures."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def scenarios_dir() -> Path:
    """The bundled scenarios/ folder."""
    return ROOT / "scenarios"


def _seed() -> int:
    import os
    import random

    return int(os.environ.get("TIGRID_SEED") or random.SystemRandom().randrange(2**32))


# A fresh seed for the random property tests in every run (CI included), printed in the
# header so that a failure can be replayed with TIGRID_SEED=<seed>.
SEED = _seed()


def pytest_report_header(config) -> str:
    return f"tigrid random seed: {SEED} (replay with TIGRID_SEED={SEED})"
