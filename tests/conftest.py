import json
from pathlib import Path

import pytest

# Everything the tests compare against lives in the repository (tests/data/README.md says where it
# comes from), so a fresh clone needs nothing beside it.
DATA = Path(__file__).resolve().parent / "data"


def reference(name: str):
    return json.loads((DATA / name).read_text())


@pytest.fixture(scope="session")
def best_seed1():
    """The best published seed-1 material (REFERENCE.md: G = 1.0355, 1.1536, 0.8584, 0.1533)."""
    return reference("single_nand_seed1.json")["materials"][0]
